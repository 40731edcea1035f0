"""[materials.NAME] tables -> material rows (vmlab/scene/scene.py's M_* columns)."""
import numpy as np

from .scene import MATERIAL_WIDTH, M_EXP, M_IOR, M_KD, M_KM, M_KS

MATERIAL_KEYS = {
    "diffuse": {"albedo"},
    "glossy": {"diffuse", "specular", "exponent"},
    "mirror": {"reflectance"},
    "glass": {"ior"},
    "black": set(),
}


def parse_materials(c, mats_doc):
    """(names, rows) of the scene's materials, in file order; c is the file's `Fields`."""
    if not isinstance(mats_doc, dict) or not mats_doc:
        c.fail("materials", "expected a table with at least one [materials.NAME]")
    names, rows = [], []
    for mname, m in mats_doc.items():
        key = f"materials.{mname}"
        t = c.choice(m, key, list(MATERIAL_KEYS))
        c.check_keys(m, MATERIAL_KEYS[t], key)
        row = np.zeros(MATERIAL_WIDTH)
        row[M_IOR] = -1.0
        if t == "diffuse":
            row[M_KD:M_KD + 3] = c.vec3(m.get("albedo", 0.8), f"{key}.albedo", nonneg=True)
        elif t == "glossy":
            row[M_KD:M_KD + 3] = c.vec3(m.get("diffuse", 0.0), f"{key}.diffuse", nonneg=True)
            row[M_KS:M_KS + 3] = c.vec3(m.get("specular", 0.5), f"{key}.specular", nonneg=True)
            row[M_EXP] = c.number(m.get("exponent", 50), f"{key}.exponent", lo=0, lo_open=True)
        elif t == "mirror":
            row[M_KM:M_KM + 3] = c.vec3(m.get("reflectance", 1.0), f"{key}.reflectance", nonneg=True)
        elif t == "glass":
            row[M_KM:M_KM + 3] = 1.0
            row[M_IOR] = c.number(m.get("ior", 1.5), f"{key}.ior", lo=0, lo_open=True)
        albedo = row[M_KD:M_KD + 3] + row[M_KS:M_KS + 3]
        if np.any(albedo > 1.0) or np.any(row[M_KM:M_KM + 3] > 1.0):
            c.fail(key, f"reflectance above 1 per channel would create energy (got {albedo.tolist()})")
        names.append(mname)
        rows.append(row)
    return names, np.array(rows)

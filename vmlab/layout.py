"""The row and column layouts the kernels read: one floor under scene/, kernels/ and engine/.

The scene builds these rows (scene/scene.py, scene/materials.py, kernels/texture.py's
TextureTable, kernels/camera.py's camera_array), the kernels read them and the engine writes the
merge records. Every one of them imports its columns from here, and this module imports nothing of
vmlab's, so no layout can pull one package into another (tests/test_import_graph.py).

Kernels read these names as compile-time constants (numba freezes a module's globals into the code
it compiles), so moving or aliasing a column costs nothing: the compiled code sees only its index.
docs/engine.md ("Data layout") describes the rows as a whole.
"""

# --- materials: SceneArrays.mats, one row of MATERIAL_WIDTH float64 per material ----------------
# A SmallVCM-style material is a combination of lobes: diffuse + Phong + mirror, and refraction
# when ior > 0 (kernels/bsdf.py): rgb kd, rgb ks, the Phong exponent, rgb km (mirror), ior.
M_KD, M_KS, M_EXP, M_KM, M_IOR = 0, 3, 6, 7, 10

# Mitsuba 3's BSDFs (kernels/microfacet.py; docs/scene-format.md, materials). M_TYPE selects the
# model: T_SMALLVCM rows (all of the above, every existing scene) keep their exact arithmetic; the
# others read the columns below. M_BACK is 1 + the row used when a path arrives from behind the
# geometric normal (0: none; one-sided materials point it at a black row).
# M_SPEC specular reflectance | M_TRANS specular transmittance, or plastic's diffuse reflectance |
# M_ETA conductor eta (rgb) or dielectric / plastic relative IOR (first) | M_K conductor k (rgb) |
# M_AU, M_AV roughness | M_DIST 0 beckmann, 1 ggx | M_VIS sample visible normals | M_FDR plastic's
# internal diffuse reflectance | M_NONLIN plastic nonlinear | M_SPW plastic's specular sampling
# weight | M_CONT Russian roulette continuation (a constant per material).
(
    M_TYPE,
    M_BACK,
    M_SPEC,
    M_TRANS,
    M_ETA,
    M_K,
    M_AU,
    M_AV,
    M_DIST,
    M_VIS,
    M_FDR,
    M_NONLIN,
    M_SPW,
    M_CONT,
) = (11, 12, 13, 16, 19, 22, 25, 26, 27, 28, 29, 30, 31, 32)
# M_TYPE's values
(
    T_SMALLVCM,
    T_CONDUCTOR,
    T_ROUGHCONDUCTOR,
    T_DIELECTRIC,
    T_THINDIELECTRIC,
    T_ROUGHDIELECTRIC,
    T_PLASTIC,
    T_ROUGHPLASTIC,
) = range(8)
T_MASKED_SMALLVCM = -1  # a SmallVCM row under a mask (M_MASKED): below every Mitsuba type
# M_TEXT: roughplastic's table of the coating's transmittance at cos theta = 0, 1/63, .., 1
# (TEXT_RES entries, Mitsuba's resolution; kernels/microfacet.py rough_tables).
M_TEXT, TEXT_RES = 33, 64
# M_DPDU: the surface's tangent dp/du (world, not normalised) at the vertex whose resolved row this
# is, for anisotropic roughness along it (Mitsuba's shading frame; kernels/microfacet.py `_frame`);
# 0 in the material table, which then shades in sampling.frame(n)'s frame.
M_DPDU = M_TEXT + TEXT_RES
# Mitsuba's mask (kernels/bsdf.py `_masked_*`): M_MASKED 1 where the row's BSDF is masked, 0
# elsewhere; M_OPACITY the probability of the row's own BSDF, the rest passes straight through (a
# null lobe). A masked row keeps its BSDF's columns; a masked SmallVCM row has M_TYPE
# T_MASKED_SMALLVCM, so that it reaches the Mitsuba branch of bsdf.py (compiled only in scenes with
# Mitsuba rows) and every other scene's kernels compile no mask code.
M_MASKED, M_OPACITY = M_DPDU + 3, M_DPDU + 4
# Mitsuba's normalmap and bumpmap wrappers (engine/vertex.py `perturb_normal`): M_NMAP 1 + the
# texture of a normal map, M_BUMP 1 + the texture of a bump map (0: none), M_BUMP_SCALE the bump
# map's scale; M_NS0 the unperturbed shading normal at the vertex whose resolved row this is (the
# frame Mitsuba's shadowing term and side test refer to; vertex.py shading_correction).
M_NMAP, M_BUMP, M_BUMP_SCALE, M_NS0 = M_DPDU + 5, M_DPDU + 6, M_DPDU + 7, M_DPDU + 8
MATERIAL_WIDTH = M_NS0 + 3

# --- textured materials: SceneArrays.mat_tex, one row of N_SLOTS + 1 int32 per material ----------
# The material parameters a texture may drive: column S_* holds the texture of that slot (-1 none),
# column N_SLOTS 1 if any slot is textured. SLOT_COLUMN is each slot's first column in the material
# row, SLOT_WIDTH its width (3 rgb, 1 a scalar: the texture's luminance, as Mitsuba's eval_1).
S_KD, S_KS, S_KM, S_SPEC, S_TRANS, S_AU, S_AV = range(7)
S_OPACITY = 7  # a mask's opacity (the texture's luminance)
SLOT_COLUMN = (M_KD, M_KS, M_KM, M_SPEC, M_TRANS, M_AU, M_AV, M_OPACITY)
SLOT_WIDTH = (3, 3, 3, 3, 3, 1, 1, 1)
N_SLOTS = 8

# --- textures: SceneArrays.tex_head, one row of TEX_HEAD float64 per texture (kernels/texture.py)
# H_TYPE a TX_* | H_OFF the texture's first entry in tex_data | H_W, H_H its size in texels |
# H_FILTER an index into FILTERS | H_WRAP an index into WRAPS | H_SU, H_SV, H_OU, H_OV the uv
# mapping u' = su u + ou, v' = sv v + ov (Mitsuba's to_uv).
H_TYPE, H_OFF, H_W, H_H, H_FILTER, H_WRAP, H_SU, H_SV, H_OU, H_OV = range(10)
TEX_HEAD = 10
TX_BITMAP, TX_CHECKERBOARD = 0, 1
FILTERS = ("nearest", "bilinear")
WRAPS = ("repeat", "mirror", "clamp")

# --- lights: SceneArrays.lights, one row of LIGHT_WIDTH float64 per light -------------------------
# An area light is one triangle or one sphere. L_TYPE's values:
L_AREA, L_POINT, L_DIRECTIONAL, L_BACKGROUND, L_ENVMAP, L_SPOT, L_SPHERE = 0, 1, 2, 3, 4, 5, 6
LIGHT_TYPE_NAMES = {
    L_AREA: "area",
    L_POINT: "point",
    L_DIRECTIONAL: "directional",
    L_BACKGROUND: "background",
    L_ENVMAP: "envmap",
    L_SPOT: "spot",
    L_SPHERE: "sphere area",
}
# Every light: its type, and L_E (rgb) the quantity it emits: radiance (area, sphere,
# background), intensity (point, spot), irradiance (directional) or the scale of its image
# (envmap).
L_TYPE, L_E = 0, 1
# Columns 4 .. 16 are each type's own; the names of one index are aliases, so that a kernel names
# what it reads (one row width for every type keeps SceneArrays.lights one array).
# area (a triangle p0, p0 + e1, p0 + e2): L_N its unit normal; L_AREA_COL the surface area of an
# area light (a triangle or a sphere)
L_P0, L_E1, L_E2, L_N, L_AREA_COL = 4, 7, 10, 13, 16
# point and spot
L_POS = 4
# sphere (and L_AREA_COL)
L_CENTRE, L_RADIUS = 4, 7
# directional: the unit direction its light travels
L_DIR = 7
# spot (Mitsuba 3's): the unit beam axis; the cosines of the cutoff angle and of the beam width; the
# cutoff angle in radians; 1 / (cutoff - beam width) (the falloff's ramp; 0 when there is none)
L_SPOT_AXIS, L_SPOT_COS_CUTOFF, L_SPOT_COS_BEAM, L_SPOT_CUTOFF, L_SPOT_INV_RAMP = 7, 10, 11, 12, 13
# envmap: the world-to-local rotation, row-major (9 columns)
L_ROT = 4
LIGHT_WIDTH = 17

# --- camera: kernels/camera.py's camera_array, one row of 19 float64 ----------------------------
# position, forward, right, up (3 each), f = W / (2 tan(fov / 2)), the film's width and height
C_POS, C_FWD, C_RIGHT, C_UP, C_F, C_W, C_H = 0, 3, 6, 9, 12, 13, 14
# Mitsuba's thinlens: the aperture's radius (0: a pinhole) and the focal plane's depth; the near and
# far clip planes' depths along the forward axis (0 and inf: no clipping)
C_LENS, C_FOCUS, C_NEAR, C_FAR = 15, 16, 17, 18

# --- merge records: mergegrid.Grid.data, one row per stored light vertex (engine/state.py) -------
# A light vertex as merging reads it: one contiguous row per vertex, kept by the merge grid in
# bucket order. The roulette of continuing the light path there (the reverse pdf's factor) is
# evaluated once per vertex (R_CONT) instead of once per merge. Its position is not in it: the grid
# keeps positions apart (mergegrid.Grid.pos).
R_WI, R_THR, R_VCM, R_VM, R_PLEN, R_CONT = 0, 3, 6, 7, 8, 9
R_PATH = 10  # the light path (its row of SubPathPdfs, for the non-recursive MIS of mis_full.py)
R_VM_D = 11  # dVM's coefficient of vc_w (per-pixel merge factors)
MERGE_RECORD = 12  # the widest record; a render's records end after the last column it reads
# (state.record_width)

# --- scattering events: what bsdf.sample drew (its last value) ----------------------------------
# Delta events (a mirror reflection, a refraction, a mask's pass-through) compare >= EVENT_REFLECT.
# The glossy lobe is SmallVCM's Phong lobe or a rough Mitsuba model's (kernels/microfacet.py).
# EVENT_PASS: a mask's null lobe, the ray goes on unchanged through the surface (kernels/bsdf.py).
EVENT_NONE, EVENT_DIFFUSE, EVENT_GLOSSY, EVENT_REFLECT, EVENT_REFRACT = 0, 1, 2, 3, 4
EVENT_PASS = 5
EVENT_PHONG = EVENT_GLOSSY

# --- participating media: one row per medium (scene/media.py builds it; kernels/media.py) ------
MED_TYPE = 0  # MED_HOMOGENEOUS or MED_HETEROGENEOUS
MED_SIGMA_T = 1  # (3) homogeneous: sigma_t * scale per channel (1/scene units)
MED_ALBEDO = 4  # (3) the albedo where MED_ALBEDO_GRID < 0
MED_SCALE = 7  # the factor on the sigma_t grid's values (heterogeneous)
MED_PHASE = 8  # PHASE_ISOTROPIC or PHASE_HG
MED_G = 9  # Henyey-Greenstein's mean cosine g
MED_SIGMA_GRID = 10  # grid row of sigma_t (heterogeneous; -1 for homogeneous)
MED_ALBEDO_GRID = 11  # grid row of the albedo, -1: constant (MED_ALBEDO)
MED_MAJORANT = 12  # heterogeneous: scale * the sigma_t grid's maximum over voxels and channels
# (Mitsuba's m_max_density); homogeneous: the largest channel of MED_SIGMA_T
MED_BOX = 13  # (6) world box outside which the medium does not interact: lo xyz, hi xyz
# (heterogeneous: the sigma_t grid's bbox, Mitsuba's intersect_aabb; homogeneous: infinite)
MED_SAMPLE_EMITTERS = 19  # 1: next-event estimation from inside the medium (Mitsuba's flag)
MEDIUM_WIDTH = 20
MED_HOMOGENEOUS, MED_HETEROGENEOUS = 0, 1
PHASE_ISOTROPIC, PHASE_HG = 0, 1

# --- grid volumes: one row per grid, its voxels in MediaArrays.grid_data ------------------------
G_RES = 0  # (3) xres, yres, zres
G_CHANNELS = 3  # 1 or 3 (one channel is grey)
G_OFFSET = 4  # index of the first value in grid_data; value (x, y, z, c) at
# offset + ((z * yres + y) * xres + x) * channels + c (Mitsuba's .vol order, x fastest)
G_FILTER = 5  # FILTER_NEAREST or FILTER_TRILINEAR
G_MAX = 6  # the largest value over voxels and channels
G_TO_LOCAL = 7  # (12) rows of the 3x4 map world -> the unit cube [0, 1]^3 of the voxels
G_BOX = 19  # (6) world bounding box of the unit cube mapped back: lo xyz, hi xyz
GRID_WIDTH = 25
FILTER_NEAREST, FILTER_TRILINEAR = 0, 1

"""[[lights]] -> point, directional and background lights."""

LIGHT_KEYS = {
    "point": {"position", "intensity"},
    "directional": {"direction", "irradiance"},
    "background": {"radiance"},
}


def parse_lights(c, doc):
    """(point, directional, background): lists of (position, intensity), (direction, irradiance), radiance or None."""
    point, directional, background = [], [], None
    lights = doc.get("lights", [])
    if not isinstance(lights, list):
        c.fail("lights", "expected an array of tables [[lights]]")
    for i, light in enumerate(lights):
        key = f"lights[{i}]"
        t = c.choice(light, key, list(LIGHT_KEYS))
        c.check_keys(light, LIGHT_KEYS[t], key, required=tuple(LIGHT_KEYS[t]))
        if t == "point":
            point.append((c.vec3(light["position"], f"{key}.position"),
                          c.vec3(light["intensity"], f"{key}.intensity", nonneg=True)))
        elif t == "directional":
            directional.append((c.vec3(light["direction"], f"{key}.direction", nonzero=True),
                                c.vec3(light["irradiance"], f"{key}.irradiance", nonneg=True)))
        else:
            if background is not None:
                c.fail(key, "only one background light is allowed")
            background = c.vec3(light["radiance"], f"{key}.radiance", nonneg=True)
    return point, directional, background

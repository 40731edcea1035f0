"""One engine for every algorithm: an iteration is light pass -> merge grid -> camera pass.

Which stages run, and which MIS terms are switched on, follows from the enabled
techniques (see params.py); the stages themselves never branch on the algorithm's name.
"""
from .camerapass import trace_camera_paths
from .common import layer_names
from .eyelight import trace_eye_light
from .lightpass import build_merge_grid, empty_vertices, trace_light_paths
from .params import ALGORITHMS, SCHEDULES, TECHNIQUES, make_params, radius_at, resolve_techniques


def render_iteration(accel, sc, cam, prm, film, layers, eye_light=False, light_only=False):
    """Add one iteration (prm.iteration) to the film sums; returns the number of light vertices stored."""
    if eye_light:
        trace_eye_light(accel, sc, cam, prm, film)
        return 0
    needs_light = prm.en_lt > 0 or prm.en_conn > 0 or prm.en_merge > 0
    lv = trace_light_paths(accel, sc, cam, prm, film, layers) if needs_light else empty_vertices(prm.n_light)
    if light_only:
        return len(lv.path)
    grid = build_merge_grid(sc, lv if prm.en_merge > 0 else empty_vertices(prm.n_light), prm.radius2 ** 0.5)
    trace_camera_paths(accel, sc, cam, prm, film, layers, lv, grid)
    return len(lv.path)


__all__ = ["ALGORITHMS", "SCHEDULES", "TECHNIQUES", "layer_names", "make_params", "radius_at",
           "render_iteration", "resolve_techniques"]

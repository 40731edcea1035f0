"""`vmlab bench --baseline`: the SmallVCM side is driven through its command line. A stand-in
script speaks that command line (scene list on -h, "done in X s", a BMP of the size it
renders), so these tests check the parsing, the resolution check and the record, not times.
The per-stage ray counts and Embree's raw rate (docs/performance.md, "Ray fraction") are checked
on a tiny render: counts exactly, rates and fractions only for their range."""

import json
import stat
import struct
import sys
from collections import defaultdict
from types import SimpleNamespace

import numpy as np
import pytest

from vmlab import bench, parallel
from vmlab.accel import Accel, _occluded
from vmlab.cli import main
from vmlab.errors import VmlabError
from vmlab.scene import load_scene

FAKE = r"""#!{python}
import struct, sys
args = sys.argv[1:]
if "-h" in args:
    print("Usage: smallvcm [ -s <scene_id> | -a <algorithm> ]\n")
    print("    -s  Selects the scene (default 0):")
    print("          0    glossy small spheres + sun (directional)")
    print("          1    glossy large mirror sphere + ceiling (area)")
    print("    -a  Selects the rendering algorithm (default vcm):")
    print("          pt   path tracing")
    sys.exit(1)
opt = dict(zip(args[::2], args[1::2]))
n = int(opt.get({flag!r}, 512))
with open(opt["-o"], "wb") as f:
    f.write(b"BM" + bytes(16) + struct.pack("<ii", n, n) + bytes(28))
with open(opt["-o"] + ".args", "w") as f:
    f.write(" ".join(args))
print("Scene:   glossy large mirror sphere + ceiling (area)")
print("Running: " + opt["-a"] + "... done in 0.25 s")
"""


def fake_binary(tmp_path, flag="-r"):
    path = tmp_path / "smallvcm"
    path.write_text(FAKE.format(python=sys.executable, flag=flag))
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return str(path)


def test_scene_list_maps_builtin_scenes(tmp_path):
    b = bench.Baseline(fake_binary(tmp_path))
    assert b.scenes == {"cbox-glossy-spheres-sun": 0, "cbox-glossy-mirror-ceiling": 1}
    assert b.resolutions([256, 512]) == [512]  # unmodified: 512^2 only
    assert bench.Baseline(fake_binary(tmp_path), "-r").resolutions([256, 512]) == [256, 512]


def test_run_passes_scene_algorithm_iterations(tmp_path):
    b = bench.Baseline(fake_binary(tmp_path), "-r")
    r = b.run("cbox-glossy-mirror-ceiling", "bpt", 96, 4)
    assert r["resolution"] == 96 and r["iterations"] == 4 and r["cpu_seconds"] == 0.25
    assert 0 < r["seconds_per_iteration"] < 60


def test_resolution_not_obeyed_is_an_error(tmp_path):
    b = bench.Baseline(fake_binary(tmp_path, flag="--size"), "-r")  # ignores -r, renders 512
    with pytest.raises(
        VmlabError, match=r"rendered 512x512, not 256x256 \(-r 256 was not obeyed\)"
    ):
        b.run("cbox-glossy-spheres-sun", "pt", 256, 2)


def test_not_a_smallvcm_binary(tmp_path):
    script = tmp_path / "other"
    script.write_text("#!/bin/sh\necho hello\n")
    script.chmod(0o755)
    with pytest.raises(VmlabError, match="printed no SmallVCM scene list"):
        bench.Baseline(str(script))
    with pytest.raises(VmlabError, match="is not an executable file"):
        bench.Baseline(str(tmp_path / "missing"))


def test_bmp_size(tmp_path):
    p = tmp_path / "a.bmp"
    p.write_bytes(b"BM" + bytes(16) + struct.pack("<ii", 320, -200) + bytes(28))
    assert bench.bmp_size(str(p)) == (320, 200)
    p.write_bytes(b"P6 1 1 255\n")
    with pytest.raises(VmlabError, match="not a BMP"):
        bench.bmp_size(str(p))


def test_cli_errors(capsys, tmp_path):
    assert main(["bench", "--baseline", str(tmp_path / "missing"), "--no-startup"]) == 2
    assert "vmlab: error: --baseline:" in capsys.readouterr().err
    assert main(["bench", "--baseline-resolution-flag=-r", "--no-startup"]) == 2
    assert "--baseline-resolution-flag needs --baseline" in capsys.readouterr().err
    assert main(["bench", "--resolutions", "256,big", "--no-startup"]) == 2
    assert "--resolutions" in capsys.readouterr().err


def test_interleaved_record(tmp_path, monkeypatch):
    """Two rounds: vmlab and the baseline alternate, each keeps its best, the ratio is of those."""
    order = []
    seconds = iter([0.30, 0.20])

    def fake_spawn(scene, algorithm, resolution, iterations):
        order.append("vmlab")
        return dict(
            scene=scene,
            algorithm=algorithm,
            resolution=resolution,
            seconds_per_iteration=next(seconds),
            rays_per_second=1e6,
            share_queries=0.1,
            share_kernels=0.8,
            share_glue=0.1,
            peak_rss_mb=100,
        )

    b = bench.Baseline(fake_binary(tmp_path), "-r")
    real_run = b.run

    def run(*a):
        order.append("baseline")
        return real_run(*a)

    monkeypatch.setattr(bench, "_spawn", fake_spawn)
    monkeypatch.setattr(b, "run", run)
    out = tmp_path / "bench.json"
    rec = bench.run_bench(
        str(out),
        resolutions=[64],
        algorithms=["vcm"],
        scenes=["cbox-glossy-mirror-ceiling"],
        iterations=2,
        mesh=False,
        progress=False,
        baseline=b,
        compile=False,
    )
    assert order == ["vmlab", "baseline", "vmlab", "baseline"]
    x = rec["runs"][0]
    assert x["seconds_per_iteration"] == 0.20 and x["rounds_seconds"] == [0.30, 0.20]
    assert x["baseline_seconds"] == min(x["baseline_rounds_seconds"])
    assert x["ratio_to_baseline"] == pytest.approx(0.20 / x["baseline_seconds"])
    assert json.loads(out.read_text())["runs"][0]["ratio_to_baseline"] == x["ratio_to_baseline"]
    table = bench.format_table(rec)
    assert "resolution set with -r" in table and f"{x['ratio_to_baseline']:.2f}" in table


def test_stage_rays_sum_to_the_rays_traced():
    """A tiny vcm render: each stage's rays, closest hit and occlusion apart, add up to the rays
    the accelerator counted; the batched queries trace closest hits only, the connections and
    light tracing occlusion only; fractions lie in [0, ~1]; the record is plain JSON."""
    before = {k: v.copy() for k, v in parallel.kernel_rays.items()}
    x = bench.measure("cbox-spheres-ceiling", "vcm", 16, 2, raw_rays=1024)
    assert not parallel.count_rays  # counting is off again for ordinary renders
    st = x["stages"]
    closest = sum(v["closest_rays_per_iteration"] for v in st.values())
    occluded = sum(v["occluded_rays_per_iteration"] for v in st.values())
    assert closest == x["closest_rays_per_iteration"] > 0
    assert occluded == x["occluded_rays_per_iteration"] > 0
    assert closest + occluded == x["rays_per_iteration"]
    assert st["_closest"]["closest_rays_per_iteration"] == closest
    assert st["camera_connect"]["occluded_rays_per_iteration"] > 0
    assert st["light_hit"]["occluded_rays_per_iteration"] > 0
    assert st["camera_hit"]["closest_rays_per_iteration"] == 0 == st["camera_hit"]["ray_fraction"]
    for v in st.values():
        assert v["seconds_per_iteration"] > 0 and 0 <= v["ray_fraction"] <= 2
    assert 0 < x["ray_fraction"] <= 2
    raw = x["raw_embree"]
    assert raw["rays"]["camera"] == raw["rays"]["bounce"] == 1024 and raw["rays"]["shadow"] > 100
    rates = [raw["closest_rays_per_second"], raw["occluded_rays_per_second"]]
    assert min(rates) <= x["raw_rays_per_second"] <= max(rates)
    assert json.loads(json.dumps(x)) == x
    bench.format_table({"runs": [x | dict(baseline_seconds=None)], "rounds": 1}, stages=True)
    # kernels count rays only while measured: Embree's raw pass after them adds none
    assert set(parallel.kernel_rays) - set(before) <= set(st)


def test_parallel_stages_count_each_stages_rays(monkeypatch):
    """Three threads on many chunks: what the closest-hit stage and the occlusion stage of one
    parallel_stages call traced is counted to each, none while counting is off."""
    monkeypatch.setattr(parallel, "threads", lambda: 3)
    accel = Accel(load_scene("cbox-spheres-ceiling").arrays)
    rng = np.random.default_rng(4)
    n = 5 * parallel.GRAIN + 3
    o, d = rng.uniform(-0.9, 0.9, (n, 3)), rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    tmax = np.where(rng.random(n) < 0.3, 0.0, 1.0)  # tmax 0: no ray
    ps = SimpleNamespace(o=o, d=d, t=np.zeros(n), prim=np.zeros(n, np.int32), u=np.zeros(n))
    ps.v, rows, occ = np.zeros(n), np.arange(n, dtype=np.int64), np.zeros(n, np.bool_)
    assert len(parallel.stage_bounds(n, 3)) > 4
    stages = [accel.trace_stage(rows, ps), (_occluded, accel.query(n), o, d, tmax, occ)]
    monkeypatch.setattr(parallel, "kernel_rays", defaultdict(lambda: np.zeros(2, np.int64)))
    parallel.parallel_stages(n, *stages)
    assert not parallel.kernel_rays
    monkeypatch.setattr(parallel, "count_rays", True)
    before = accel.rays_traced_apart
    parallel.parallel_stages(n, *stages)
    assert list(parallel.kernel_rays["_closest"]) == [n, 0]
    assert list(parallel.kernel_rays["_occluded"]) == [0, np.sum(tmax > 0)]
    assert list(accel.rays_traced_apart - before) == [n, np.sum(tmax > 0)]
    accel.occluded(o, d, tmax)  # parallel_for counts too
    assert list(parallel.kernel_rays["_occluded"]) == [0, 2 * np.sum(tmax > 0)]


def test_embree_rate():
    """Embree's own rate is positive for both queries, and absent without triangles."""
    arrays = load_scene("cbox-spheres-ceiling").arrays
    accel = Accel(arrays)
    rng = np.random.default_rng(5)
    o, d = rng.uniform(-0.9, 0.9, (3000, 3)), rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    assert accel.embree_rate(o, d, np.full(3000, np.inf)) > 0
    assert accel.embree_rate(o, d, np.ones(3000), occlusion=True) > 0
    spheres = Accel(arrays._replace(tri_v=arrays.tri_v[:0]))
    assert spheres.embree_rate(o, d, np.ones(3000)) is None


def test_stages_flag_prints_the_stage_table(capsys, monkeypatch, tmp_path):
    """`vmlab bench --stages` prints each run's stage kernels under the main table; a record
    without the stage fields (an older one) prints dashes."""
    run = dict(
        scene="cbox-spheres-ceiling",
        resolution=64,
        algorithm="pt",
        seconds_per_iteration=0.5,
        baseline_seconds=None,
        ratio_to_baseline=None,
        rays_per_second=2e6,
        raw_rays_per_second=8e6,
        ray_fraction=0.25,
        share_queries=0.2,
        share_kernels=0.7,
        share_glue=0.1,
        peak_rss_mb=100,
        kernel_shares={"camera_connect": 0.3},
        raw_embree=dict(
            closest_rays_per_second=9e6,
            occluded_rays_per_second=7e6,
            camera_rays_per_second=12e6,
            bounce_rays_per_second=8e6,
        ),
        stages={
            "camera_connect": dict(
                seconds_per_iteration=0.15,
                closest_rays_per_iteration=0.0,
                occluded_rays_per_iteration=70000.0,
                ray_fraction=0.0667,
            )
        },
    )
    monkeypatch.setattr(bench, "run_bench", lambda *a, **k: dict(runs=[run], rounds=1))
    assert main(["bench", "--stages", "--no-startup", "--out", str(tmp_path / "b.json")]) == 0
    out = capsys.readouterr().out
    assert "    8.0  0.25 " in out  # raw Mray/s and the iteration's ray fraction
    assert "Embree alone 9.0 Mray/s closest hit (camera 12.0, bounce 8.0), 7.0 occlusion" in out
    assert "camera_connect" in out and " 30.0%           0       70000  0.07" in out
    old = {k: v for k, v in run.items() if k not in ("raw_rays_per_second", "ray_fraction")}
    old.pop("stages"), old.pop("raw_embree")
    table = bench.format_table(dict(runs=[old], rounds=1), stages=True)
    assert "      -     - " in table and "Embree alone - Mray/s" in table


def test_start_up_line_gives_cpu_seconds_when_recorded():
    new = {
        "pt_cold_seconds": 9.1,
        "pt_warm_seconds": 0.8,
        "pt_cold_cpu_seconds": 15.2,
        "pt_warm_cpu_seconds": 0.9,
    }
    assert "pt cold 9.1 s / warm 0.8 s (CPU 15.2 / 0.9 s)" in bench.format_table(
        {"compile": new, "runs": [], "rounds": 2}
    )
    old = {
        "pt_cold_seconds": 9.1,
        "pt_warm_seconds": 0.8,
    }  # a record from before CPU seconds were kept
    line = bench.format_table({"compile": old, "runs": [], "rounds": 2}).splitlines()[0]
    assert line.endswith("pt cold 9.1 s / warm 0.8 s")

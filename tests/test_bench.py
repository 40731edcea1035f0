"""`vmlab bench --baseline`: the SmallVCM side is driven through its command line. A stand-in
script speaks that command line (scene list on -h, "done in X s", a BMP of the size it
renders), so these tests check the parsing, the resolution check and the record, not times."""

import json
import stat
import struct
import sys

import pytest

from vmlab import bench
from vmlab.cli import main
from vmlab.errors import VmlabError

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

"""Error metrics on small images whose values are known by hand."""

import math
import subprocess
import sys

import numpy as np
import pytest

from vmlab.errors import VmlabError
from vmlab.exp.config import Mask
from vmlab.exp.metrics import compare, errors, image_metrics, noise_floor, parse_rect


def test_constant_images():
    ref = np.ones((4, 6, 3))
    img = np.zeros((4, 6, 3))
    e = errors(img, ref)
    assert e["mse"] == 1.0
    assert e["rmse"] == 1.0
    assert e["relmse"] == pytest.approx(1.0 / 1.01)
    assert e["mean_difference"] == -1.0


def test_known_values_and_mask():
    ref = np.zeros((2, 2, 3))
    ref[0, 0] = 1.0
    img = ref.copy()
    img[0, 0] = [2.0, 1.0, 1.0]  # error 1 in one channel of one pixel
    img[1, 1] = [0.5, 0.5, 0.5]  # error 0.5 in every channel of another
    e = errors(img, ref, rel_epsilon=0.01)
    assert e["mse"] == pytest.approx((1.0 + 3 * 0.25) / 12)
    assert e["relmse"] == pytest.approx((1.0 / 1.01 + 3 * 0.25 / 0.01) / 12)
    assert e["rmse"] == pytest.approx(math.sqrt((1.0 + 0.75) / 12))
    assert e["mean_difference"] == pytest.approx((1.0 + 1.5) / 12)
    top_left = errors(img, ref, rect=(0, 0, 1, 1))  # x0, y0, x1, y1 exclusive: pixel (0, 0) only
    assert top_left["mse"] == pytest.approx(1.0 / 3)
    bottom_right = errors(img, ref, rect=(1, 1, 2, 2))
    assert bottom_right["mse"] == pytest.approx(0.25)
    assert bottom_right["relmse"] == pytest.approx(25.0)


def test_rect_is_x_then_y():
    ref = np.zeros((3, 5, 3))
    img = ref.copy()
    img[0, 4] = 1.0  # row 0 (top), column 4
    assert errors(img, ref, rect=(4, 0, 5, 1))["mse"] == 1.0
    assert errors(img, ref, rect=(0, 0, 4, 3))["mse"] == 0.0


def test_image_metrics_columns():
    ref = np.ones((4, 4, 3))
    img = ref * 1.1
    m = image_metrics(img, ref, [Mask("a", (0, 0, 2, 2)), Mask("b", (2, 2, 4, 4))])
    assert set(m) == {
        "mse",
        "relmse",
        "rmse",
        "mse_a",
        "relmse_a",
        "rmse_a",
        "mse_b",
        "relmse_b",
        "rmse_b",
    }
    assert m["mse"] == pytest.approx(0.01) and m["mse_a"] == pytest.approx(0.01)


def test_noise_floor_is_mean_variance():
    var = np.zeros((2, 2, 3))
    var[0, 0] = 3.0
    assert noise_floor(var) == pytest.approx(3 * 3.0 / 12)
    assert noise_floor(var, (0, 0, 1, 1)) == 3.0
    assert noise_floor(None) is None


def test_shape_mismatch_and_empty_mask():
    with pytest.raises(VmlabError, match="differ in size"):
        errors(np.zeros((2, 2, 3)), np.zeros((3, 2, 3)))
    with pytest.raises(VmlabError, match="no pixels"):
        errors(np.zeros((2, 2, 3)), np.zeros((2, 2, 3)), rect=(5, 5, 6, 6))


def test_parse_rect():
    assert parse_rect("1,2,3,4") == (1, 2, 3, 4)
    for bad in ("1,2,3", "3,0,1,4", "a,b,c,d", "-1,0,2,2"):
        with pytest.raises(VmlabError, match="--mask"):
            parse_rect(bad)


def test_compare_exr_files(tmp_path):
    from vmlab.film import write_exr

    ref = np.full((4, 4, 3), 0.5)
    img = ref.copy()
    img[:2, :2] += 0.25  # exact in float32
    a, b = str(tmp_path / "a.exr"), str(tmp_path / "b.exr")
    write_exr(a, img)
    write_exr(b, ref)
    r = compare(a, b)
    assert r["mse"] == pytest.approx(0.0625 / 4)
    assert r["mean_difference"] == pytest.approx(0.25 / 4)
    assert r["pixels"] == 16
    r = compare(a, b, mask="0,0,2,2")
    assert r["mse"] == pytest.approx(0.0625) and r["rmse"] == pytest.approx(0.25)
    assert r["relmse"] == pytest.approx(0.0625 / 0.26)
    assert r["pixels"] == 4
    with pytest.raises(VmlabError, match="outside"):
        compare(a, b, mask="0,0,8,8")
    with pytest.raises(VmlabError, match="not found"):
        compare(str(tmp_path / "missing.exr"), b)


@pytest.mark.full
def test_compare_cli(tmp_path):
    from vmlab.film import write_exr

    a, b = str(tmp_path / "a.exr"), str(tmp_path / "b.exr")
    write_exr(a, np.zeros((2, 2, 3)))
    write_exr(b, np.ones((2, 2, 3)))
    out = subprocess.run(
        [sys.executable, "-m", "vmlab", "compare", a, b], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert "mse" in out.stdout and "1" in out.stdout and "mean_difference" in out.stdout
    out = subprocess.run(
        [sys.executable, "-m", "vmlab", "compare", a, b, "--mask", "0,0"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "--mask" in out.stderr

"""Every script in examples/ runs against a real robot side in another process and does what it says."""

from __future__ import annotations

import subprocess
import sys

import pytest
from PIL import Image

from tests.test_integration.procs import ROOT, python_env, robot_side

pytestmark = pytest.mark.zenoh


@pytest.fixture(scope="module")
def endpoint(tmp_path_factory):
    with robot_side(tmp_path_factory.mktemp("sim") / "sim.log", "--video-rate", "5", "--video-size",
                    "160x120") as (ep, _, _):
        yield ep

def example(name: str, endpoint: str, *args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, str(ROOT / "examples" / name), "--connect", endpoint, *args], cwd=ROOT,
                         env=python_env(), capture_output=True, text=True, timeout=timeout, check=False)
    assert out.returncode == 0, f"{name} failed:\n{out.stdout}\n{out.stderr}"
    return out


def test_watch_joints_prints_the_states(endpoint: str) -> None:
    out = example("watch_joints.py", endpoint, "--count", "5", "--joints", "rms_")
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 5 and all("shoulder_yaw=" in line for line in lines)
    seqs = [int(line.split()[1]) for line in lines]
    assert seqs == sorted(seqs) and len(set(seqs)) == 5


def test_plot_joint_draws_the_move(endpoint: str, tmp_path) -> None:
    png = tmp_path / "pan.png"
    out = example("plot_joint.py", endpoint, "--joint", "fts_head_pan", "--seconds", "3", "--out", str(png))
    assert "samples of fts_head_pan" in out.stdout
    n = int(out.stdout.split()[0])
    assert n > 100, "3 s of 60 Hz state"
    with Image.open(png) as img:
        assert img.size == (640, 360)
        navy = sum(1 for px in img.convert("RGB").tobytes().hex(" ", 3).split() if px == "000080")
    assert navy > 200, "the curve is drawn"


def test_fly_square_visits_every_corner_and_closes(endpoint: str) -> None:
    out = example("fly_square.py", endpoint, "--side", "0.06", "--speed", "0.05", timeout=120.0)
    corners = [line for line in out.stdout.splitlines() if line.startswith("corner")]
    assert len(corners) == 4
    closing_mm = float(out.stdout.split("square closed within")[1].split()[0])
    assert closing_mm < 8.0


def test_route_camera_saves_a_frame(endpoint: str, tmp_path) -> None:
    jpg = tmp_path / "frame.jpg"
    out = example("route_camera.py", endpoint, "--camera", "bay_aft_port", "--pan", "10", "--out", str(jpg))
    assert "saved bay_aft_port frame" in out.stdout
    with Image.open(jpg) as img:
        assert img.format == "JPEG" and img.size == (160, 120)

"""Layering and packaging: the numpy layers import no PyBullet; the wheel carries its assets."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

NUMPY_LAYERS = [
    "swarm_env.core.params",
    "swarm_env.core.model",
    "swarm_env.core.references",
    "swarm_env.core.sliding",
    "swarm_env.core.simulation",
    "swarm_env.allocation",
    "swarm_env.robots.tracking",
    "swarm_env.robots.model",
    "swarm_env.robots.two_loop",
    "swarm_env.scenarios.regulation",
    "swarm_env.scenarios.wmr_circle",
    "swarm_env.envs.point_mass",
]


def test_numpy_layers_do_not_import_pybullet():
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in NUMPY_LAYERS)
        + "bad = sorted(m for m in sys.modules if m.startswith('pybullet'))\n"
        + "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_robots_is_the_only_module_importing_pybullet():
    importers = sorted(
        p.relative_to(ROOT).as_posix()
        for p in (ROOT / "swarm_env").rglob("*.py")
        if "import pybullet" in p.read_text() or "from pybullet" in p.read_text()
    )
    assert importers == ["swarm_env/robots/world.py"]


@pytest.mark.slow
def test_wheel_ships_assets_and_entry_point(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(tmp_path)],
        check=True,
    )
    (wheel,) = tmp_path.glob("swarm_env-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        entry = next(n for n in names if n.endswith("entry_points.txt"))
        assert "energetic-swarm = swarm_env.cli:main" in zf.read(entry).decode()
    assert "swarm_env/assets/diffdrive.urdf" in names
    assert not any(n.startswith("tests/") for n in names)

"""Layering and packaging: the numpy layers import no PyBullet; the wheel carries its assets,
configurations and shipped models, and runs every command from outside the checkout."""

import os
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


SMOKE = """
import pathlib, sys
import gymnasium, numpy as np
import swarm_env
from swarm_env.assets import asset_path
from swarm_env.rl.config import config_path
from swarm_env.rl.policies import shipped_model_path, shipped_models
here = pathlib.Path(sys.argv[1]).resolve()
models = ["ppo-pointmass-residual", "ppo-pointmass-virtual", "ppo-robots-randomized-residual"]
assert shipped_models() == models, shipped_models()
for path in (
    pathlib.Path(swarm_env.__file__),
    asset_path("diffdrive.urdf"),
    config_path("ppo"),
    *(shipped_model_path(name) for name in models),
):
    assert here in path.resolve().parents, (path, here)
    assert path.is_file(), path
for env_id in ("EnergeticSwarm-v0", "EnergeticSwarmPointMass-v0"):
    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, reward, term, trunc, info = env.step(np.zeros(env.action_space.shape))
    assert np.isfinite(obs).all() and np.isfinite(reward) and not term
    env.close()
# every subcommand's help, and tiny real commands, from the installed wheel
import contextlib, io
from swarm_env.cli import build_parser, main
sub = next(a for a in build_parser()._actions if type(a).__name__ == "_SubParsersAction")
for name in sub.choices:
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            main([name, "--help"])
        except SystemExit as exc:
            assert exc.code == 0, (name, exc.code)
    assert name
with contextlib.redirect_stdout(io.StringIO()):
    assert main(["envelope-check", "--T", "10", "--J", "12", "--u-max", "17", "--json"]) == 0
    out = str(here.parent / "reg")
    assert main(["run", "regulation", "--duration", "1", "--out", out, "--quiet"]) == 0
    assert (here.parent / "reg" / "metrics.json").is_file()
    # the shipped models by name, found in the installed package
    out = here.parent / "cmp"
    policies = "expert," + ",".join(models)
    argv = ["compare", "--env", "EnergeticSwarmPointMass-v0", "--policies", policies]
    argv += ["--episodes", "1", "--steps", "5", "--no-transfer", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    assert (out / "comparison.csv").read_text().count("ppo-pointmass-") == 2
# the benchmarks are not in the wheel: outside a checkout the command says so (exit 2)
err = io.StringIO()
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
    assert main(["bench", "model", "--quick"]) == 2
assert "source checkout" in err.getvalue(), err.getvalue()
print("ok")
"""


def _install_and_smoke(wheel: Path, tmp_path: Path) -> None:
    """Install ``wheel`` into a folder outside the checkout and run SMOKE from there."""
    target = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--target",
            str(target),
            str(wheel),
        ],
        check=True,
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(target)  # ahead of the editable install of the checkout
    out = subprocess.run(
        [sys.executable, "-c", SMOKE, str(target)],
        cwd=tmp_path,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    assert out.stdout.strip().endswith("ok")


def _setup_packages() -> list[str]:
    """The ``packages`` setup.py gives setuptools (setup() itself is not run)."""
    import setuptools

    captured: dict = {}
    code = compile((ROOT / "setup.py").read_text(), "setup.py", "exec")
    real, setuptools.setup = setuptools.setup, lambda **kw: captured.update(kw)
    cwd = os.getcwd()
    try:
        os.chdir(ROOT)  # find_packages looks in the working directory
        exec(code, {"__name__": "__main__"})
    finally:
        os.chdir(cwd)
        setuptools.setup = real
    return captured["packages"]


def test_an_editable_install_finds_its_benchmarks_from_any_directory(tmp_path):
    """``energetic-swarm bench`` from outside the checkout: the benchmarks beside the
    imported package (an editable install) are found, not refused."""
    code = (
        "from swarm_env.cli.args import benchmarks_module\n"
        "m = benchmarks_module()\n"
        "import pathlib, sys\n"
        "print(pathlib.Path(m.__file__).resolve().parent.parent, callable(m.run_benchmarks))"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, check=True,
        capture_output=True, text=True,
    )  # fmt: skip
    assert out.stdout.split() == [str(ROOT), "True"]


def test_every_folder_of_code_is_a_found_package():
    # find_packages skips a folder without __init__.py: every folder holding code must be
    # found, and the mapped data folders are listed too
    packages = set(_setup_packages())
    folders = {
        ".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "swarm_env").rglob("*.py")
    }
    assert folders <= packages, f"not packaged: {sorted(folders - packages)}"
    assert {"swarm_env.assets", "swarm_env.agents"} <= packages


#: The trained models, shipped as package data of swarm_env.agents (agents/models/).
SHIPPED = {f"swarm_env/agents/models/ppo-pointmass-{mode}.zip" for mode in ("virtual", "residual")}


def _wheel_names(wheel: Path) -> set[str]:
    with zipfile.ZipFile(wheel) as zf:
        return set(zf.namelist())


@pytest.mark.slow
def test_wheel_installed_elsewhere_finds_its_data_and_steps_both_envs(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(tmp_path)],
        check=True,
    )
    (wheel,) = tmp_path.glob("swarm_env-*.whl")
    names = _wheel_names(wheel)
    assert {"swarm_env/assets/diffdrive.urdf", "swarm_env/agents/ppo.yml"} <= names
    assert SHIPPED <= names
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / "swarm_env").rglob("*.py")}
    assert modules <= names, sorted(modules - names)
    assert not any(n.startswith(("tests/", "benchmarks/", "assets/", "agents/")) for n in names)
    with zipfile.ZipFile(wheel) as zf:
        entry = next(n for n in names if n.endswith("entry_points.txt"))
        assert "energetic-swarm = swarm_env.cli:main" in zf.read(entry).decode()
    _install_and_smoke(wheel, tmp_path)


@pytest.mark.slow
def test_sdist_builds_a_wheel_with_the_same_files(tmp_path):
    sdist_dir, wheel_dir = tmp_path / "sdist", tmp_path / "wheel"
    code = "import sys; from setuptools import build_meta as b; print(b.build_sdist(sys.argv[1]))"
    subprocess.run(
        [sys.executable, "-c", code, str(sdist_dir)], cwd=ROOT, check=True, capture_output=True
    )
    (sdist,) = sdist_dir.glob("swarm_env-*.tar.gz")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(sdist), "--no-deps", "-q", "-w", str(wheel_dir)],
        check=True,
    )
    (wheel,) = wheel_dir.glob("swarm_env-*.whl")
    names = _wheel_names(wheel)
    assert {"swarm_env/assets/diffdrive.urdf", "swarm_env/agents/ppo.yml"} <= names
    assert SHIPPED <= names
    _install_and_smoke(wheel, tmp_path)


def test_editable_install_maps_the_top_level_data_folders():
    from swarm_env.assets import asset_path

    import swarm_env
    from swarm_env.rl.config import config_path

    if ROOT not in Path(swarm_env.__file__).resolve().parents:
        pytest.skip("swarm_env is not installed from this checkout")
    assert asset_path("diffdrive.urdf").resolve() == ROOT / "assets" / "diffdrive.urdf"
    assert config_path("ppo").resolve() == ROOT / "agents" / "ppo.yml"

"""Installing: light imports for the theory and plotting entry points, and a wheel that runs.

The wheel test builds ``torchrl_oscar`` from a copy of this checkout, installs it (``--no-deps``)
into a throwaway venv that sees the current interpreter's dependencies but not the source tree
nor its editable install, and runs ``oscar-train`` / ``oscar-plot`` from an empty folder. The
build itself warns of nothing, and the wheel's metadata carries the license and a torch bound
that TorchRL accepts.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import venv
import zipfile
from email.parser import Parser
from importlib.metadata import requires
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]

# one xdist worker builds the wheel and its venv once for every test here (``make test``)
pytestmark = pytest.mark.xdist_group("packaging")

# Module -> top-level packages that importing it must not load.
LIGHT_IMPORTS = {
    "torchrl_oscar.theory": ("torchrl", "gymnasium", "dm_control"),
    "torchrl_oscar.analysis": ("torchrl", "hydra", "gymnasium"),
    "torchrl_oscar.plot": ("torchrl", "hydra", "gymnasium"),
}
_LOADED = """
import importlib, json, pkgutil, sys
module = importlib.import_module({module!r})
if {walk!r} and hasattr(module, "__path__"):  # a package: its submodules too
    for info in pkgutil.walk_packages(module.__path__, module.__name__ + "."):
        importlib.import_module(info.name)
print(json.dumps(sorted(name for name in {forbidden!r} if name in sys.modules)))
"""


def _python(code: str, *, python: str = sys.executable, cwd: Path | None = None, env=None) -> str:
    result = subprocess.run(
        [python, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout.strip().splitlines()[-1]


@pytest.mark.integration
@pytest.mark.parametrize("module", sorted(LIGHT_IMPORTS))
def test_light_modules_do_not_import_the_practical_stack(module: str) -> None:
    forbidden = LIGHT_IMPORTS[module]
    walk = module in ("torchrl_oscar.theory", "torchrl_oscar.analysis")  # packages: every module
    code = _LOADED.format(module=module, walk=walk, forbidden=forbidden)
    loaded = json.loads(_python(code))
    assert loaded == [], f"import {module} loads {loaded}"


@pytest.mark.integration
def test_top_level_names_are_lazy_and_complete() -> None:
    out = _python(
        """
        import json, sys
        import torchrl_oscar
        eager = sorted(n for n in ("torchrl", "gymnasium", "tensordict") if n in sys.modules)
        from torchrl_oscar import SINDyDynamics, get_task, make_env
        from torchrl_oscar.envs import ACROBOT_ENV_ID, OscarModelEnv
        import gymnasium
        print(json.dumps(dict(
            eager=eager,
            missing=[n for n in torchrl_oscar.__all__ if not hasattr(torchrl_oscar, n)],
            undir=sorted(set(torchrl_oscar.__all__) - set(dir(torchrl_oscar))),
            same=torchrl_oscar.OscarModelEnv is OscarModelEnv,
            registered=ACROBOT_ENV_ID in gymnasium.registry,
        )))
        """
    )
    report = json.loads(out)
    assert report == dict(eager=[], missing=[], undir=[], same=True, registered=True)
    import torchrl_oscar

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        torchrl_oscar.nope


def test_conf_dir_is_the_top_level_folder_in_a_checkout() -> None:
    from torchrl_oscar.theory.run_regret import CONF_DIR as DPCBE_CONF_DIR
    from torchrl_oscar.training import CONF_DIR

    assert CONF_DIR == DPCBE_CONF_DIR == ROOT / "conf"


# --- the wheel, installed away from the source tree ------------------------------------------


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The wheel built from a copy of the checkout (what a build sees of it: the package, conf/
    and the files pyproject names), and the build's verbose output."""
    src = tmp_path_factory.mktemp("src")
    for name in ("torchrl_oscar", "conf"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    out = tmp_path_factory.mktemp("wheel")
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation"]
    cmd += ["--no-index", "--verbose", "-w", str(out), str(src)]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    (path,) = out.glob("torchrl_oscar-*.whl")
    return path, result.stdout + result.stderr


@pytest.fixture(scope="module")
def wheel(build: tuple[Path, str]) -> Path:
    return build[0]


@pytest.mark.integration
def test_the_build_warns_of_nothing(build: tuple[Path, str]) -> None:
    # pip -v indents the backend's own output (where a deprecated pyproject key is reported)
    backend = [line for line in build[1].splitlines() if line.startswith(" ")]
    assert backend, "no build output to check"
    warned = [line for line in backend if "warn" in line.lower() or "deprecat" in line.lower()]
    assert warned == []


def _lower_bound(requirements: list[str], name: str) -> Version:
    """The ``>=`` bound of ``name`` among unconditional requirement strings."""
    (req,) = [r for r in map(Requirement, requirements) if r.name == name and r.marker is None]
    (bound,) = [Version(s.version) for s in req.specifier if s.operator == ">="]
    return bound


@pytest.mark.integration
def test_wheel_metadata_has_the_license_and_a_torch_bound_torchrl_accepts(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as archive:
        (name,) = [n for n in archive.namelist() if n.endswith(".dist-info/METADATA")]
        metadata = Parser().parsestr(archive.read(name).decode())
        licenses = [n for n in archive.namelist() if n.endswith(".dist-info/licenses/LICENSE")]
        license_text = archive.read(licenses[0]).decode() if licenses else ""
    assert metadata["License-Expression"] == "MIT"
    assert metadata["License-File"] == "LICENSE"
    assert "MIT License" in license_text and "torchrl_oscar contributors" in license_text
    ours = metadata.get_all("Requires-Dist")
    # our lower bound on torch is at least the one the installed TorchRL declares
    assert _lower_bound(ours, "torch") >= _lower_bound(requires("torchrl"), "torch")


@pytest.mark.integration
def test_wheel_holds_every_module_and_config(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    package = ROOT / "torchrl_oscar"
    expected = {f"torchrl_oscar/{p.relative_to(package)}" for p in package.rglob("*.py")}
    expected.add("torchrl_oscar/py.typed")
    expected |= {
        f"torchrl_oscar/conf/{p.relative_to(ROOT / 'conf')}" for p in ROOT.glob("conf/**/*.yaml")
    }
    assert len(expected) > 80
    assert sorted(expected - names) == []
    assert not [n for n in names if n.startswith(("conf/", "tests/"))]


@pytest.fixture(scope="module")
def installed(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A venv holding only the wheel; the dependencies come from this interpreter's
    site-packages through a plain path line (its ``.pth`` files, the editable finder among
    them, are not run). Returns its ``bin`` folder, site-packages, an empty cwd and an env."""
    root = tmp_path_factory.mktemp("venv")
    venv.create(root, with_pip=False, symlinks=True)
    env_bin = root / "bin"
    python = env_bin / "python"
    site = Path(_python("import sysconfig; print(sysconfig.get_paths()['purelib'])", python=python))
    deps = dict.fromkeys(sysconfig.get_paths()[key] for key in ("purelib", "platlib"))
    (site / "_torchrl_oscar_test_deps.pth").write_text("".join(f"{d}\n" for d in deps))
    cmd = [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps"]
    cmd += ["--no-index", "--quiet", str(wheel)]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(MPLBACKEND="Agg", WANDB_MODE="disabled", HYDRA_FULL_ERROR="1")
    cwd = tmp_path_factory.mktemp("elsewhere")
    return dict(bin=env_bin, site=site, cwd=cwd, env=env)


def _run(installed: dict, *args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(a) for a in args],
        capture_output=True,
        text=True,
        cwd=installed["cwd"],
        env=installed["env"],
        timeout=600,
    )


def _main_config_dir(printed: str) -> Path:
    """The primary config folder Hydra composed from, read from ``--cfg all`` output."""
    from omegaconf import OmegaConf

    sources = OmegaConf.create(printed).hydra.runtime.config_sources
    (source,) = [s for s in sources if s.provider == "main"]
    return Path(source.path)


@pytest.mark.integration
def test_installed_package_is_the_wheel(installed: dict) -> None:
    out = _python(
        "import torchrl_oscar; print(torchrl_oscar.__file__)",
        python=installed["bin"] / "python",
        cwd=installed["cwd"],
        env=installed["env"],
    )
    assert Path(out) == installed["site"] / "torchrl_oscar" / "__init__.py"


@pytest.mark.integration
def test_installed_oscar_train_composes_from_the_wheels_configs(installed: dict) -> None:
    train = installed["bin"] / "oscar-train"
    result = _run(installed, train, "--cfg", "all", "env=swingup")  # = --cfg job + hydra
    assert result.returncode == 0, result.stderr[-3000:]
    # Composing at all means every group's YAML was found (conf/paper/ included).
    assert "name: swingup" in result.stdout and "imagined_batch:" in result.stdout
    assert _main_config_dir(result.stdout) == installed["site"] / "torchrl_oscar" / "conf"
    assert list(installed["cwd"].iterdir()) == []  # --cfg writes nothing


@pytest.mark.integration
def test_installed_dpcbe_entry_composes_from_the_wheels_configs(installed: dict) -> None:
    python = installed["bin"] / "python"
    result = _run(installed, python, "-m", "torchrl_oscar.theory.run_regret", "--cfg", "all")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "dpcbe:" in result.stdout and "experiment:" in result.stdout
    assert _main_config_dir(result.stdout) == installed["site"] / "torchrl_oscar" / "conf"


@pytest.fixture(scope="module")
def installed_run(installed: dict, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("run") / "sac"
    result = _run(
        installed,
        installed["bin"] / "oscar-train",
        "algo=sac",
        "episodes=1",
        "env.max_steps=20",
        "logger=none",
        "progress=false",
        "algo.network.actor.num_cells=[32,32]",
        "algo.network.critic.num_cells=[32,32]",
        f"run_dir={run_dir}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return run_dir


@pytest.mark.integration
def test_installed_oscar_train_runs_one_episode(installed_run: Path) -> None:
    assert (installed_run / "results.csv").is_file()
    assert (installed_run / "config.yaml").is_file()


@pytest.mark.integration
def test_installed_oscar_plot(installed: dict, installed_run: Path) -> None:
    plot = installed["bin"] / "oscar-plot"
    result = _run(installed, plot, "--help")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "usage: oscar-plot" in result.stdout
    out = installed_run.parent / "plots"
    result = _run(installed, plot, installed_run, "--out", out)
    assert result.returncode == 0, result.stderr[-3000:]
    assert list(out.glob("*.png"))

"""Sweeps beyond the joblib launcher, on real clusters started on this machine (127.0.0.1 only):
a Ray head (``ray start --head``) through ``hydra/launcher=ray_cluster``, a private Ray instance
through ``hydra/launcher=ray_local`` with a stale Ray session file present, and a single-node
Slurm (``scripts/local_slurm.sh``) through ``hydra/launcher=slurm`` with one job requeued
mid-run. Every sweep's rows equal the basic launcher's. Also the launcher configs themselves.

The cluster tests skip only where Ray's launcher or Debian's ``slurm-wlm``/``munge`` cannot be
had (``.ci/run`` installs the latter as root); a cluster that is there but fails, fails."""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hydra.utils import instantiate
from training_utils import REPO

from torchrl_oscar.results import read_run
from torchrl_oscar.training import compose

#: the tests that start clusters: one xdist worker, one after another (ports, CPUs), sharing the
#: basic launcher's rows
ONE_WORKER = pytest.mark.xdist_group("cluster")

#: the Slurm sweep's and the basic launcher's episodes; the Ray sweeps run the first two (a run's
#: first rows do not depend on its episode budget: tests/test_sweeps.py)
EPISODES, RAY_EPISODES = 4, 2
#: a 2-job MountainCar SAC sweep of seconds-long jobs (300-step episodes leave the Slurm test time
#: to requeue a job between its first and its last episode)
SWEEP = [
    "+experiment=fig2a_mountaincar_curves",
    "algo=sac",
    "seed=0,1",
    f"episodes={EPISODES}",
    "env.max_steps=300",
    "algo.warmup_episodes=1",
    "algo.eval_every=1",
    "algo.eval_episodes=1",
    "algo.batch_size=16",
    "algo.network.actor.num_cells=[32,32]",
    "algo.network.critic.num_cells=[32,32]",
    "progress=false",
    "logger=none",
]
#: Ray's knobs for a test: loopback only (Ray rewrites a --node-ip-address of 127.0.0.1 to the
#: machine's network address unless its single-machine mode is on), no usage reporting
RAY_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
SLURM_COMMANDS = (
    "munged",
    "mungekey",
    "slurmctld",
    "slurmd",
    "sbatch",
    "scontrol",
    "squeue",
    "sinfo",
    "scancel",
)


def _clean_env(**extra: str) -> dict[str, str]:
    """This process's environment without any outside Ray or Slurm, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "SLURM_", "SUBMITIT_"))}
    return {**env, **extra}


def _train_command(sweep_dir: Path, *overrides: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "torchrl_oscar.train",
        *SWEEP,
        f"hydra.sweep.dir={sweep_dir}",
        *overrides,
    ]


def _sweep(sweep_dir: Path, *overrides: str, env: dict[str, str]) -> None:
    """``oscar-train`` the 2-job sweep into ``sweep_dir``; its output on failure."""
    done = subprocess.run(
        _train_command(sweep_dir, *overrides),
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=420,
        check=False,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-4000:]


def _rows(sweep_dir: Path, episodes: int = EPISODES) -> dict[int, list[dict[str, float]]]:
    """Each seed's results rows, without the wall-clock column."""
    rows = {}
    for seed in (0, 1):
        meta, seed_rows = read_run(sweep_dir / f"sac_seed{seed}")
        assert (meta.env, meta.algo, meta.seed) == ("mountaincar", "sac", seed)
        rows[seed] = [{k: v for k, v in r.items() if k != "wall_s"} for r in seed_rows]
        assert [int(r["episode"]) for r in rows[seed]] == list(range(1, episodes + 1))
    assert rows[0] != rows[1]  # two seeds, two runs
    return rows


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _short_tmp(prefix: str) -> Path:
    """A folder under /tmp: Ray's and munge's unix socket paths must stay under 107 bytes."""
    return Path(tempfile.mkdtemp(prefix=prefix, dir="/tmp"))


@pytest.fixture(scope="module")
def basic_rows(tmp_path_factory) -> dict[int, list[dict[str, float]]]:
    """The sweep's rows from Hydra's basic launcher (the jobs one after another, here)."""
    sweep = tmp_path_factory.mktemp("basic") / "sweep"
    _sweep(sweep, "hydra/launcher=basic", env=_clean_env())
    return _rows(sweep)


# --------------------------------------------------------------------------------------- Ray


def _ray_cli() -> Path:
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    ray = Path(sys.executable).with_name("ray")
    if not ray.is_file():
        pytest.skip(f"Ray's command-line tool is not next to {sys.executable}")
    return ray


@pytest.fixture(scope="module")
def ray_token(tmp_path_factory) -> Path:
    """A Ray auth token made as a user makes one (``ray get-auth-token --generate``, which
    writes ``~/.ray/auth_token``), here under a temporary home: ray 2.61's ``ray start`` refuses
    to start without one, and every process of the cluster reads it (RAY_AUTH_TOKEN_PATH)."""
    home = tmp_path_factory.mktemp("ray_home")
    done = subprocess.run(
        [str(_ray_cli()), "get-auth-token", "--generate"],
        env=_clean_env(HOME=str(home)),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    token = home / ".ray" / "auth_token"
    assert token.read_text().strip() == done.stdout.strip() != ""
    return token


@pytest.fixture
def ray_head(ray_token) -> Iterator[tuple[str, dict[str, str]]]:
    """``ray start --head --block`` on 127.0.0.1 in its own process group (its own temp folder
    and ports); yields its address and the environment that reaches it, then stops it by its
    process group."""
    temp = _short_tmp("oscar-ray-")
    port = _free_port()
    env = _clean_env(RAY_AUTH_TOKEN_PATH=str(ray_token), **RAY_ENV)
    log = (temp / "head.log").open("w")
    head = subprocess.Popen(
        [
            str(_ray_cli()),
            "start",
            "--head",
            "--node-ip-address=127.0.0.1",
            f"--port={port}",
            f"--ray-client-server-port={_free_port()}",
            f"--dashboard-agent-listen-port={_free_port()}",
            "--num-cpus=2",
            "--include-dashboard=false",
            "--disable-usage-stats",
            f"--temp-dir={temp}",
            "--block",
        ],
        env={**env, "RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S": "0"},  # stop at once when told
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 180
        while "Ray runtime started" not in (temp / "head.log").read_text():
            assert head.poll() is None, (temp / "head.log").read_text()[-3000:]
            assert time.monotonic() < deadline, (temp / "head.log").read_text()[-3000:]
            time.sleep(0.2)
        address = f"127.0.0.1:{port}"
        assert (temp / "ray_current_cluster").read_text().strip() == address  # loopback only
        yield address, env
    finally:
        _stop_group(head)
        log.close()
        shutil.rmtree(temp, ignore_errors=True)


def _stop_group(process: subprocess.Popen) -> None:
    """SIGTERM to the group ``process`` leads (``start_new_session``), SIGKILL after 60 s;
    then no process of it is left."""
    group = process.pid
    try:
        os.killpg(group, signal.SIGTERM)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        process.poll()  # reap the leader
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)
    os.killpg(group, signal.SIGKILL)
    process.wait(timeout=30)


@pytest.mark.integration
@ONE_WORKER
def test_a_sweep_on_a_running_ray_head_gives_the_basic_launchers_rows(
    ray_head, basic_rows, tmp_path
) -> None:
    """The documented cluster path: a head started with ``ray start`` (token and all), reached
    through RAY_ADDRESS; hydra-ray-launcher's object_store_memory must not reach ray.init."""
    address, env = ray_head
    sweep = tmp_path / "ray_cluster"
    _sweep(
        sweep,
        "hydra/launcher=ray_cluster",
        f"episodes={RAY_EPISODES}",
        env={**env, "RAY_ADDRESS": address},
    )
    assert _rows(sweep, RAY_EPISODES) == {s: r[:RAY_EPISODES] for s, r in basic_rows.items()}


@pytest.mark.integration
@ONE_WORKER
def test_ray_local_starts_its_own_instance_despite_a_stale_session_file(
    ray_token, basic_rows, tmp_path, monkeypatch
) -> None:
    """Ray's session file names a cluster that has ended (as after an earlier ``ray start``)
    and RAY_ADDRESS names it too: ``address=local`` still starts a new instance, where Ray's
    default ``address=None`` would try to attach to the dead one."""
    import ray

    temp = _short_tmp("oscar-ray-")
    try:
        stale = f"127.0.0.1:{_free_port()}"  # nothing listens there
        (temp / "ray_current_cluster").write_text(stale)
        # the file is live: Ray's default address reads it and goes to attach (and refuses a
        # local instance's settings), which is what made the old config fail
        monkeypatch.delenv("RAY_ADDRESS", raising=False)
        with pytest.raises(ValueError, match="When connecting to an existing cluster"):
            ray.init(address=None, _temp_dir=str(temp), num_cpus=1)
        assert not ray.is_initialized()
        env = _clean_env(RAY_AUTH_TOKEN_PATH=str(ray_token), RAY_ADDRESS=stale, **RAY_ENV)
        sweep = tmp_path / "ray_local"
        _sweep(
            sweep,
            "hydra/launcher=ray_local",
            "hydra.launcher.ray.init.num_cpus=2",
            f"++hydra.launcher.ray.init._temp_dir={temp}",
            f"episodes={RAY_EPISODES}",
            env=env,
        )
        assert _rows(sweep, RAY_EPISODES) == {s: r[:RAY_EPISODES] for s, r in basic_rows.items()}
        assert (temp / "ray_current_cluster").read_text() == stale  # untouched
        assert any(temp.glob("session_*/logs"))  # the new instance lived in this temp folder
    finally:
        shutil.rmtree(temp, ignore_errors=True)


def test_ray_cluster_config_reads_the_cluster_address(monkeypatch) -> None:
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.1:6379")
    cfg = compose(["+experiment=fig1b_acrobot_curves", "hydra/launcher=ray_cluster"])
    assert cfg.hydra.launcher.ray.init.address == "10.0.0.1:6379"
    assert cfg.hydra.launcher.ray.remote.num_cpus == cfg.threads


def test_ray_configs_pass_nothing_that_ray_init_refuses_and_local_means_a_new_instance(
    monkeypatch,
) -> None:
    """hydra-ray-launcher 1.2.2 adds object_store_memory to ray.init unless the key is present
    (``setdefault``); ray.init refuses it when connecting. ``ray_local`` names "local" (a new
    instance whatever RAY_ADDRESS or Ray's session file say), never None."""
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    cluster = compose(["+experiment=fig2a_mountaincar_curves", "hydra/launcher=ray_cluster"])
    init = cluster.hydra.launcher.ray.init
    assert init.address == "auto"
    assert "object_store_memory" in init and init.object_store_memory is None
    assert init.setdefault("object_store_memory", 78643200) is None  # what the plugin does
    local = compose(["+experiment=fig2a_mountaincar_curves", "hydra/launcher=ray_local"])
    assert local.hydra.launcher.ray.init.address == "local"
    assert local.hydra.launcher.ray.remote.num_cpus == local.threads
    for cfg in (cluster, local):
        launcher = instantiate(cfg.hydra.launcher)
        assert type(launcher).__name__ == "RayLauncher"


# ------------------------------------------------------------------------------------- Slurm


def _local_slurm_script(action: str, folder: Path) -> subprocess.CompletedProcess[str]:
    """``scripts/local_slurm.sh <action> <folder>`` (start or stop), its output captured."""
    script = REPO / "scripts" / "local_slurm.sh"
    return subprocess.run(
        ["bash", str(script), action, str(folder)],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )


@pytest.fixture(scope="module")
def local_slurm() -> Iterator[dict[str, str]]:
    """``scripts/local_slurm.sh start`` in a folder of its own; yields the environment that
    reaches it (SLURM_CONF), then ``stop`` (its jobs cancelled, its daemons by pid)."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    missing = [c for c in SLURM_COMMANDS if shutil.which(c) is None]
    if missing:
        pytest.skip(
            f"no {', '.join(missing)}: the Slurm test needs Debian's slurm-wlm and munge "
            "(apt-get install -y slurm-wlm munge; .ci/run installs them as root)"
        )
    folder = _short_tmp("oscar-slurm-")
    try:
        done = _local_slurm_script("start", folder)
        assert done.returncode == 0, done.stdout + done.stderr
        yield _clean_env(SLURM_CONF=str(folder / "slurm.conf"))
    finally:
        stop = _local_slurm_script("stop", folder)
        assert stop.returncode == 0, stop.stdout + stop.stderr
        shutil.rmtree(folder, ignore_errors=True)


def _slurm(env: dict[str, str], *command: str) -> str:
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, f"{command}: {done.stderr}"
    return done.stdout


def test_slurm_launcher_config_composes_and_instantiates() -> None:
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    cfg = compose(["+experiment=fig2a_mountaincar_curves", "hydra/launcher=slurm", "threads=2"])
    launcher_cfg = cfg.hydra.launcher
    assert launcher_cfg._target_.endswith("SlurmLauncher")
    assert launcher_cfg.cpus_per_task == 2  # follows the run's torch threads
    assert launcher_cfg.max_num_timeout > 0  # requeued jobs resume from their checkpoint
    launcher = instantiate(launcher_cfg)
    assert type(launcher).__name__ == "SlurmLauncher"
    assert launcher.params["cpus_per_task"] == 2


@pytest.mark.integration
@ONE_WORKER
def test_a_slurm_sweep_with_a_job_requeued_mid_run_gives_the_uninterrupted_rows(
    local_slurm, basic_rows, tmp_path
) -> None:
    """``scontrol requeue`` of seed 0's array task after its first episode: Slurm sends SIGTERM,
    the run finishes that episode, checkpoints and exits; the requeued job resumes from the
    checkpoint (resume=auto) and the sweep's rows equal the basic launcher's."""
    env = local_slurm
    sweep = tmp_path / "slurm"
    overrides = ["hydra/launcher=slurm", "hydra.launcher.mem_gb=1", "hydra.launcher.timeout_min=30"]
    train = subprocess.Popen(
        _train_command(sweep, *overrides),
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        results = sweep / "sac_seed0" / "results.csv"
        deadline = time.monotonic() + 300
        while not (results.is_file() and len(results.read_text().splitlines()) >= 2):
            assert train.poll() is None, train.communicate()[0][-4000:]
            assert time.monotonic() < deadline, _slurm(env, "squeue")
            time.sleep(0.1)
        # array task id -> job id, e.g. {"0": "12_0", "1": "12_1"}
        queue = _slurm(env, "squeue", "-h", "-o", "%K %i").splitlines()
        tasks = dict(line.split() for line in queue)
        job = tasks["0"]  # array task 0 is the sweep's first job, seed 0 (checked below)
        _slurm(env, "scontrol", "requeue", job)
        output, _ = train.communicate(timeout=420)
        assert train.returncode == 0, output[-4000:]
    finally:
        if train.poll() is None:
            train.kill()
            train.wait()
    # the job's log (submitit's, appended to by the requeued attempt): the first attempt
    # stopped on SIGTERM mid-run, the second resumed from that checkpoint
    log = "".join(p.read_text() for p in sorted((sweep / ".submitit" / job).glob("*_log.*")))
    assert "stopped by SIGTERM; checkpoint written" in log
    resumed = re.findall(r"Resumed from \S+ at step (\d+)", log)
    assert len(resumed) == 1 and 1 <= int(resumed[0]) < EPISODES, resumed
    assert (sweep / "sac_seed0" / "config_resumed.yaml").is_file()
    assert not (sweep / "sac_seed1" / "config_resumed.yaml").exists()  # seed 1 ran through
    assert _rows(sweep) == basic_rows

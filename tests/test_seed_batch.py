"""K seeds of one config in one process (``seed=[0,1,2]``): each seed's folder is a
single-seed run's folder, resume continues all of them, and bad seed lists fail early."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from training_utils import tiny, train_cli, wait_for_rows, wandb_record

import torchrl_oscar.training.dyna as dyna
from torchrl_oscar.results import read_run
from torchrl_oscar.training import ConfigError, compose, run
from torchrl_oscar.training.checkpointing import latest_checkpoint
from torchrl_oscar.training.factories import make_seed_group

pytestmark = pytest.mark.integration  # trains runs (tiers: tests/conftest.py)


def _rows(run_dir: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in read_run(run_dir)[1]]


def _files(run_dir: Path) -> set[str]:
    """What a run folder holds, the logger's folder named without its seed."""
    return {p.name.replace(f"seed{read_run(run_dir)[0].seed}", "seedN") for p in run_dir.iterdir()}


@pytest.mark.parametrize("algo", ["oscar", "sindy_sac", "sac"])
def test_each_seed_writes_what_a_single_seed_run_writes(algo, tmp_path) -> None:
    env = "acrobot"  # episodes of different lengths: seeds finish their episodes apart
    single = tmp_path / "single"
    run(compose(tiny(algo, env, single, "seed=1")))
    summaries = run(compose(tiny(algo, env, tmp_path / "batched", "seed=[0,1,2]")))
    assert [s.run_dir.name for s in summaries] == ["seed0", "seed1", "seed2"]
    for k, summary in enumerate(summaries):
        folder = tmp_path / "batched" / f"seed{k}"
        meta, rows = read_run(folder)
        assert (meta.env, meta.algo, meta.seed) == (env, algo, k)
        assert [int(r["episode"]) for r in rows] == [1, 2]
        assert _files(folder) == _files(single)
        saved = OmegaConf.load(folder / "config.yaml")
        assert (saved.seed, saved.run_dir) == (k, str(folder))
        assert latest_checkpoint(folder) is not None
        assert {"loss/actor", "loss/qvalue"} <= set(summary.last_metrics)
    # the seeds are not copies of one another
    assert summaries[0].last_metrics["loss/qvalue"] != summaries[1].last_metrics["loss/qvalue"]


def test_seeds_networks_start_as_in_their_single_seed_runs(tmp_path) -> None:
    """Seed k's actor, critics, targets and α start as in the single-seed run of seed k,
    whichever other seeds share the process."""
    from torchrl_oscar import get_task
    from torchrl_oscar.training.config import seed_configs
    from torchrl_oscar.training.factories import make_seed_group

    def initial(seeds: str, slot: int) -> dict:
        folder = tmp_path / seeds.strip("[]").replace(",", "_")
        cfg = compose(tiny("oscar", "mountaincar", folder, f"seed={seeds}"))
        group = make_seed_group(seed_configs(cfg), get_task("mountaincar"))
        return group.learner.seed(slot).state_dict()

    alone, first, second = initial("1", 0), initial("[1,2]", 0), initial("[5,1]", 1)
    for name in ("actor", "critic", "target_critic", "log_alpha"):
        for a, b, c in zip(alone[name], first[name], second[name], strict=True):
            assert torch.equal(a, b) and torch.equal(a, c), name


@pytest.mark.parametrize("algo", ["oscar", "sac"])
def test_a_k_seed_run_resumes_exactly_like_an_uninterrupted_one(algo, tmp_path) -> None:
    seeds = "seed=[0,3]"
    straight = run(compose(tiny(algo, "acrobot", tmp_path / "straight", seeds, "episodes=4")))
    split = tmp_path / "split"
    run(compose(tiny(algo, "acrobot", split, seeds, "episodes=2")))
    resumed = run(compose(tiny(algo, "acrobot", split, seeds, "episodes=4", f"resume={split}")))
    for k, (s, r) in enumerate(zip(straight, resumed, strict=True)):
        assert r.returns == s.returns[2:], k
        assert r.last_metrics["loss/qvalue"] == s.last_metrics["loss/qvalue"]
        seed = (0, 3)[k]
        assert _rows(split / f"seed{seed}") == _rows(tmp_path / "straight" / f"seed{seed}")
        assert [x["after_episode"] for x in read_run(split / f"seed{seed}")[0].resumes] == [2]


def test_a_seed_that_reaches_stop_at_return_stops_and_the_others_go_on(
    tmp_path, monkeypatch
) -> None:
    """Seeds stop one by one: a solved seed writes no more rows while the rest continue, in a
    batch rebuilt without it from the checkpoints (a spy on the real group factory counts the
    seeds of each batch)."""
    sizes = []

    def counting(cfgs, task):
        sizes.append(len(cfgs))
        return make_seed_group(cfgs, task)

    seeds = "seed=[0,1,2,3]"
    no_eval = "algo.eval_episodes=0"  # only training returns count
    free = run(compose(tiny("sac", "mountaincar", tmp_path / "free", seeds, "episodes=3", no_eval)))
    first = sorted(s.returns[0] for s in free)
    threshold = (first[1] + first[2]) / 2  # two seeds' first episodes reach it, two do not
    monkeypatch.setattr(dyna, "make_seed_group", counting)
    stopped = run(
        compose(
            tiny(
                "sac",
                "mountaincar",
                tmp_path / "stop",
                seeds,
                "episodes=3",
                no_eval,
                f"stop_at_return={threshold}",
            )
        )
    )
    for f, s in zip(free, stopped, strict=True):
        assert s.returns[0] == f.returns[0]  # nothing before the first check changed
        assert len(read_run(s.run_dir)[1]) == len(s.returns)
        assert all(r < threshold for r in s.returns[:-1])  # it went on while unsolved
        assert len(s.returns) == 3 or s.returns[-1] >= threshold  # and stopped once solved
    counts = sorted(len(s.returns) for s in stopped)
    assert counts[:2] == [1, 1] and counts[2] > 1  # the others went on past the first two
    assert sizes[:2] == [4, 2] and sizes == sorted(sizes, reverse=True)  # the batch shrank
    for s in stopped:  # the seeds that went on continued from their episode-1 checkpoints
        resumed = [r["after_episode"] for r in read_run(s.run_dir)[0].resumes]
        assert resumed[:1] == ([1] if len(s.returns) > 1 else []), s.run_dir


def test_a_compiled_batch_stays_compiled_when_it_regroups(tmp_path, monkeypatch) -> None:
    """``compile=true``: the batch rebuilt after a seed stopped compiles its own graphs. The
    stopped batch's graphs would fill dynamo's recompile limit (8 per function), and the new
    one would fall back to eager without a word; here hitting the limit is an error."""
    seeds, no_eval = "seed=[0,1]", "algo.eval_episodes=0"
    free = run(compose(tiny("oscar", "mountaincar", tmp_path / "free", seeds, no_eval)))
    threshold = sum(s.returns[0] for s in free) / 2  # one seed's random warm-up reaches it
    torch._dynamo.reset()  # graphs of earlier tests count too
    monkeypatch.setattr(torch._dynamo.config, "fail_on_recompile_limit_hit", True)
    stop = f"stop_at_return={threshold}"
    compiled = run(
        compose(tiny("oscar", "mountaincar", tmp_path / "c", seeds, no_eval, stop, "compile=true"))
    )
    assert sorted(len(s.returns) for s in compiled) == [1, 2]  # it regrouped, and trained on
    assert [s.returns[0] for s in compiled] == [s.returns[0] for s in free]


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("seed=[0,0]", "distinct"),
        ("seed=[]", "list of distinct"),
        ("seed=[-1,2]", ">= 0"),
        ("precision=fp16", "allowed: fp32, bf16"),
    ],
)
def test_bad_seed_lists_and_precisions_fail_before_training(override, message, tmp_path) -> None:
    with pytest.raises(ConfigError, match=message):
        run(compose(tiny("oscar", "mountaincar", tmp_path, override)))
    assert not any(tmp_path.iterdir())


def test_a_bf16_run_records_its_precision_so_it_is_not_pooled_with_fp32_runs(tmp_path) -> None:
    run(compose(tiny("oscar", "mountaincar", tmp_path, "precision=bf16")))
    meta, rows = read_run(tmp_path)
    assert meta.precision == "bf16"
    assert len(rows) == 2


def test_default_run_folder_names_the_seeds() -> None:
    cfg = compose(["seed=[0,1,2]"])
    assert "_seeds0-2_" in str(cfg.run_dir)
    assert "_seed4_" in str(compose(["seed=4"]).run_dir)


def _shorten_seed(monkeypatch, slot: int, max_steps: int) -> list:
    """Build the K-run as usual, then cap seed ``slot``'s real episodes at ``max_steps`` (its
    StepCounter), so the seeds' episodes end at different steps; returns the built groups."""
    from torchrl.envs import StepCounter

    import torchrl_oscar.training.dyna as dyna

    built, factory = [], dyna.make_seed_group

    def shortened(cfgs, task):
        group = factory(cfgs, task)
        env = group.seeds[slot].env
        counters = [t for t in env.transform if isinstance(t, StepCounter)]
        assert counters, "swing-up's time limit is a StepCounter"
        counters[0].max_steps = max_steps
        built.append(group)
        return group

    monkeypatch.setattr(dyna, "make_seed_group", shortened)
    return built


@pytest.mark.parametrize("algo", ["sac", "oscar"])
def test_seeds_whose_episodes_end_early_sit_out_exactly_their_missing_updates(
    algo, tmp_path, monkeypatch
) -> None:
    """Seed 1's episodes are 45 steps, seed 0's 60. SAC updates once per real step of each
    seed's own episodes (after the warm-up); OSCAR imagines N_m = 0.5 x each seed's own
    episode length. Each seed's update count is its own, not the longest seed's."""
    built = _shorten_seed(monkeypatch, slot=1, max_steps=45)  # >= 41 transitions to fit
    extra = ["seed=[0,1]", "episodes=3"]
    if algo == "oscar":
        extra += ["algo.imagined_steps=null", "algo.imagined_steps_per_real_step=0.5"]
    summaries = run(compose(tiny(algo, "swingup", tmp_path, *extra)))
    learner = built[0].learner
    lengths = [[int(r["length"]) for r in read_run(s.run_dir)[1]] for s in summaries]
    assert lengths == [[60, 60, 60], [45, 45, 45]]
    if algo == "sac":
        expected = [sum(ls[1:]) for ls in lengths]  # warm-up episode 1 has no updates
    else:
        expected = [sum(round(0.5 * n) for n in ls) for ls in lengths]  # from the first fit
    assert learner.updates == expected


def test_each_seed_gets_its_own_wandb_run(tmp_path) -> None:
    """W&B in one process holds one run per seed (``reinit="create_new"``): each seed's
    folder has its own offline run, with its own id, its metrics and its own config."""
    run(compose(tiny("sac", "mountaincar", tmp_path, "seed=[0,1]", "logger=wandb")))
    ids = []
    for k in (0, 1):
        (offline,) = sorted((tmp_path / f"seed{k}" / "wandb").glob("offline-run-*"))
        (record,) = offline.glob("run-*.wandb")
        ids.append(record.stem)
        blob = wandb_record(offline, [b"train/return", b"loss/qvalue"])
        assert b"train/return" in blob and b"loss/qvalue" in blob
        assert str(tmp_path / f"seed{k}").encode() in blob  # its config's run_dir
    assert ids[0] != ids[1]


def test_the_cli_trains_a_list_of_seeds_and_draws_each(tmp_path) -> None:
    out = tmp_path / "k"
    process = train_cli(*tiny("sac", "mountaincar", out, "seed=[0,1]", "logger=none"))
    _, err = process.communicate(timeout=600)
    assert process.returncode == 0, err[-2000:]
    for k in (0, 1):
        assert (out / f"seed{k}" / "returns.png").is_file()


def test_sigterm_stops_every_seed_with_a_checkpoint(tmp_path) -> None:
    """A signal ends the round: every seed writes its checkpoint, the CLI exits 143, and
    resume=auto continues every seed from there."""
    out = tmp_path / "k"
    overrides = tiny("sac", "mountaincar", out, "seed=[0,1]", "episodes=200", "logger=none")
    process = train_cli(*overrides, "checkpoint_every=50")
    wait_for_rows(out / "seed1", 2, process, timeout=300)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "Traceback" not in err and f"resume={out}" in err
    counts = {len(read_run(out / f"seed{k}")[1]) for k in (0, 1)}
    assert len(counts) == 1  # the seeds stopped at the same episode
    (n,) = counts
    for k in (0, 1):
        assert latest_checkpoint(out / f"seed{k}").name.endswith(f"{n:012d}")

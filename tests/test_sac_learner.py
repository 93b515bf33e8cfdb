"""The K-seed SAC learner against TorchRL's own ``SACLoss``, ``SoftUpdate`` and ``Adam``."""

from __future__ import annotations

import copy
import functools
import warnings
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.objectives import SACLoss

from torchrl_oscar.agents import SACLearner, make_actor, make_critic
from torchrl_oscar.agents.adam import SeedStackedAdam
from torchrl_oscar.agents.sac import cpu_has_fast_bf16

pytestmark = pytest.mark.integration  # torch.compile tests: minutes (tiers: tests/conftest.py)

OBS = Composite(observation=Unbounded((3,)), W=Unbounded((2, 4)))
ACTION = Bounded(-torch.ones(2), torch.ones(2), (2,))
KEYS = ["observation", "W"]


def _learner(k: int, **kw) -> tuple[SACLearner, list, list]:
    torch.manual_seed(0)
    actors = [make_actor(OBS, ACTION, KEYS, num_cells=(32, 32)) for _ in range(k)]
    critics = [make_critic(OBS, ACTION, KEYS, num_cells=(32, 32)) for _ in range(k)]
    return SACLearner(actors, critics, **kw), actors, critics


def _batch(k: int, b: int = 64) -> TensorDict:
    g = torch.Generator().manual_seed(1)
    terminated = torch.rand(k, b, 1, generator=g) < 0.2

    def state() -> dict:
        return {
            "observation": torch.randn(k, b, 3, generator=g),
            "W": torch.randn(k, b, 2, 4, generator=g),
        }

    return TensorDict(
        {
            **state(),
            "action": torch.rand(k, b, 2, generator=g) * 2 - 1,
            "next": {
                **state(),
                "reward": torch.randn(k, b, 1, generator=g),
                "terminated": terminated,
                "done": terminated.clone(),
            },
        },
        batch_size=[k, b],
    )


def _reference_losses(learner: SACLearner, actors, critics, **kw) -> list[SACLoss]:
    """One TorchRL ``SACLoss`` per seed, holding the learner's current parameters."""
    out = []
    for s, (actor, critic) in enumerate(zip(actors, critics, strict=True)):
        loss = SACLoss(
            actor_network=copy.deepcopy(actor),
            qvalue_network=copy.deepcopy(critic),
            num_qvalue_nets=2,
            delay_actor=False,
            delay_qvalue=True,
            **kw,
        )
        loss.make_value_estimator(gamma=learner.gamma)
        pair = learner.critic_members[2 * s : 2 * s + 2]
        targets = learner.target_members[2 * s : 2 * s + 2]
        with torch.no_grad():
            for name, members in (
                ("qvalue_network_params", pair),
                ("target_qvalue_network_params", targets),
            ):
                params = getattr(loss, name)
                for key, dst in params.items(True, True):
                    src = torch.stack([m.get_parameter(".".join(key[1:])) for m in members])
                    dst.data.copy_(src)
            for key, dst in loss.actor_network_params.items(True, True):
                dst.data.copy_(actor.get_parameter(".".join(key)))
            loss.log_alpha.data.copy_(learner.log_alpha[s])
        out.append(loss)
    return out


@pytest.mark.filterwarnings("ignore:No target network updater")
@pytest.mark.parametrize("k", [1, 3])
@pytest.mark.parametrize(
    "options",
    [
        {"loss_function": "l2"},
        {"loss_function": "smooth_l1", "fixed_alpha": True, "alpha_init": 0.3},
    ],
    ids=["l2-tuned-alpha", "smooth_l1-fixed-alpha"],
)
def test_losses_and_gradients_equal_torchrl_sac_loss(k, options) -> None:
    """Same parameters, batch and random numbers: every loss, α, the entropy and every
    gradient (actor, both critics, log α) of each seed equal ``SACLoss``'s."""
    learner, actors, critics = _learner(k, **options)
    references = _reference_losses(learner, actors, critics, **options)
    fixed_alpha = options.get("fixed_alpha", False)
    batch = _batch(k)
    torch.manual_seed(7)
    ours = learner.losses(batch.clone())
    (ours["loss_actor"] + ours["loss_qvalue"] + ours["loss_alpha"]).sum().backward()
    torch.manual_seed(7)  # SACLoss draws the target action, then the actor's, seed by seed
    for s, loss in enumerate(references):
        theirs = loss(batch[s].clone())
        (theirs["loss_actor"] + theirs["loss_qvalue"] + theirs["loss_alpha"]).backward()
        for key in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
            torch.testing.assert_close(ours[key][s], theirs[key].detach(), rtol=1e-5, atol=1e-6)
        # actor gradients: the stack's slice s against SACLoss's actor parameters
        ref_actor = {".".join(kk): v.grad for kk, v in loss.actor_network_params.items(True, True)}
        ours_actor = _member_grads(learner.actor, s)
        ref_actor = {k2.split("body.")[1]: v for k2, v in ref_actor.items()}
        assert ours_actor.keys() == ref_actor.keys()
        for name, g in ours_actor.items():
            torch.testing.assert_close(g, ref_actor[name], rtol=1e-4, atol=1e-6, msg=name)
        ref_q = {".".join(kk[1:]): v.grad for kk, v in loss.qvalue_network_params.items(True, True)}
        for q in range(2):
            for name, g in _member_grads(learner.critic, 2 * s + q).items():
                torch.testing.assert_close(g, ref_q[name][q], rtol=1e-4, atol=1e-6, msg=name)
        if not fixed_alpha:
            torch.testing.assert_close(learner.log_alpha.grad[s], loss.log_alpha.grad)


def _member_grads(stack, m: int) -> dict[str, torch.Tensor]:
    """Gradients of member ``m`` of a ``StackedMLP``, named as in ``FlatConcatMLP``."""
    out = {}
    layers = [i for i, step in enumerate(stack._plan) if step[0] == "linear"]
    norms = [i for i, step in enumerate(stack._plan) if step[0] == "norm"]
    for j, i in enumerate(layers):
        out[f"net.{i}.weight"] = stack.weights[j].grad[m].T
        out[f"net.{i}.bias"] = stack.biases[j].grad[m, 0]
    for j, i in enumerate(norms):
        out[f"net.{i}.weight"] = stack.norm_weights[j].grad[m, 0]
        out[f"net.{i}.bias"] = stack.norm_biases[j].grad[m, 0]
    return out


# --------------------------------------------------------------------------- Adam
@pytest.mark.parametrize("compiled", [False, True], ids=["eager", "compiled"])
def test_seed_stacked_adam_is_torch_adam_per_seed_and_skips_inactive_seeds(compiled) -> None:
    """Each seed's slice follows ``torch.optim.Adam`` on that slice alone; a seed outside
    ``active`` neither moves nor counts the step (its later bias correction is its own)."""
    g = torch.Generator().manual_seed(0)
    stacked = [
        torch.randn(3, 4, 5, generator=g, requires_grad=True),
        torch.randn(3, 7, generator=g, requires_grad=True),
    ]
    ours = SeedStackedAdam(stacked, lr=0.01, compile=compiled)
    singles = [[p[s].detach().clone().requires_grad_(True) for p in stacked] for s in range(3)]
    theirs = [torch.optim.Adam(ps, lr=0.01) for ps in singles]
    schedule = [None, [True, False, True], [False, False, True], None, [True, True, False]]
    for active in schedule:
        grads = [torch.randn(p.shape, generator=g) for p in stacked]
        for p, grad in zip(stacked, grads, strict=True):
            p.grad = grad.clone()
        ours.step(None if active is None else torch.tensor(active))
        for s in range(3):
            if active is None or active[s]:
                for p, grad in zip(singles[s], grads, strict=True):
                    p.grad = grad[s].clone()
                theirs[s].step()
    for s in range(3):
        for p, single in zip(stacked, singles[s], strict=True):
            torch.testing.assert_close(p.detach()[s], single.detach(), rtol=1e-6, atol=1e-7)
    assert ours.steps.tolist() == [4, 3, 4]


# ------------------------------------------------------------------ masked update
def test_a_seed_outside_active_is_left_exactly_as_it_was() -> None:
    learner, _, _ = _learner(3)
    batch = _batch(3)
    learner.update(batch)
    before = learner.seed(1).state_dict()
    learner.update(batch, active=torch.tensor([True, False, True]))
    after = learner.seed(1).state_dict()
    for name in ("actor", "critic", "target_critic", "log_alpha"):
        assert all(torch.equal(a, b) for a, b in zip(before[name], after[name], strict=True)), name
    for name, state in before["optimizers"].items():
        assert torch.equal(state["step"], after["optimizers"][name]["step"]), name
        assert all(
            torch.equal(a, b)
            for a, b in zip(state["exp_avg"], after["optimizers"][name]["exp_avg"], strict=True)
        )
    assert learner.updates == [2, 1, 2]
    metrics = learner.pop_metrics()
    assert all(
        set(m) == {"loss/actor", "loss/qvalue", "loss/alpha", "loss/alpha_value", "loss/entropy"}
        for m in metrics
    )
    assert learner.pop_metrics() == [{}, {}, {}]  # read once


def test_one_seed_of_a_k_run_trains_as_the_k1_learner_on_its_slice() -> None:
    """Seed 1 of a 3-seed learner, updated on its slice with seed 1's random numbers, ends
    where a 1-seed learner holding the same start ends (no leak between seeds)."""
    big, _, _ = _learner(3)
    small, _, _ = _learner(1)
    small.seed(0).load_state_dict(big.seed(1).state_dict())
    batch = _batch(3)
    for step in range(3):
        torch.manual_seed(step)
        noise = big._noise(batch.batch_size[1:], torch.device("cpu"))
        big._noise = functools.partial(_fixed, noise)
        small._noise = functools.partial(_fixed, noise[:, 1:2])
        big.update(batch)
        small.update(batch[1:2])
    ours, theirs = big.seed(1).state_dict(), small.seed(0).state_dict()
    for name in ("actor", "critic", "target_critic", "log_alpha"):
        for a, b in zip(ours[name], theirs[name], strict=True):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def _fixed(noise: torch.Tensor, *_) -> torch.Tensor:
    return noise


def test_soft_update_is_torchrl_soft_update_of_each_seeds_critics() -> None:
    """target ← (1 − τ)·target + τ·online after the step, as ``SoftUpdate(tau=τ)``."""
    learner, _, _ = _learner(2, tau=0.2)
    online = [p.detach().clone() for p in learner.critic.parameters()]
    target = [p.detach().clone() for p in learner.target_critic.parameters()]
    assert all(torch.equal(a, b) for a, b in zip(online, target, strict=True))
    learner.update(_batch(2))
    new_online = [p.detach() for p in learner.critic.parameters()]
    for old, new, now in zip(target, new_online, learner.target_critic.parameters(), strict=True):
        torch.testing.assert_close(now.detach(), 0.8 * old + 0.2 * new, rtol=1e-6, atol=1e-7)
    assert max(float((a - b).abs().max()) for a, b in zip(online, new_online, strict=True)) > 1e-4


# ------------------------------------------------------------------ acting, state
def test_the_stacked_policy_and_each_seeds_actor_compute_with_the_trained_tensors() -> None:
    learner, actors, _ = _learner(3)
    policy = learner.policy()
    td = _batch(3, b=5).select("observation", "W")

    def outputs() -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            stacked = policy(td.clone())
            per_seed = [actors[s](td[s].clone()) for s in range(3)]
        for s in range(3):
            torch.testing.assert_close(stacked["loc"][s], per_seed[s]["loc"], rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(
                stacked["scale"][s], per_seed[s]["scale"], rtol=1e-5, atol=1e-6
            )
        return stacked["loc"]

    before = outputs()
    learner.update(_batch(3))
    after = outputs()
    assert not torch.allclose(before, after)


def test_seeds_draw_independent_noise() -> None:
    """Two seeds with equal parameters on equal batches still get different losses."""
    learner, _, _ = _learner(2)
    learner.seed(1).load_state_dict(learner.seed(0).state_dict())
    batch = _batch(1).expand(2, 64).clone()
    losses = learner.losses(batch)
    assert losses["loss_actor"][0] != losses["loss_actor"][1]


def test_a_seeds_state_moves_to_another_slot_intact() -> None:
    a, _, _ = _learner(2)
    a.update(_batch(2))
    b, _, _ = _learner(3)
    b.seed(2).load_state_dict(a.seed(1).state_dict())
    src, dst = a.seed(1).state_dict(), b.seed(2).state_dict()
    for name in ("actor", "critic", "target_critic", "log_alpha"):
        assert all(torch.equal(x, y) for x, y in zip(src[name], dst[name], strict=True))
    assert dst["updates"] == 1 and b.updates == [0, 0, 1]


def test_bf16_computes_close_to_fp32_and_keeps_fp32_state() -> None:
    fp32, _, _ = _learner(2)
    bf16, _, _ = _learner(2, precision="bf16")
    batch = _batch(2)
    torch.manual_seed(3)
    ref = fp32.losses(batch)
    torch.manual_seed(3)
    low = bf16.losses(batch)
    for key in ("loss_actor", "loss_qvalue"):
        torch.testing.assert_close(low[key], ref[key], rtol=0.05, atol=0.05)
    bf16.update(batch)
    assert all(p.dtype == torch.float32 for p in bf16.actor.parameters())
    assert all(t.dtype == torch.float32 for t in bf16.optimizers["critic"].exp_avg)


def _cpuinfo_flags() -> set[str] | None:
    info = Path("/proc/cpuinfo")
    if not info.is_file():
        return None
    lines = [line for line in info.read_text().splitlines() if line.startswith("flags")]
    return set(lines[0].split(":", 1)[1].split()) if lines else None


def test_fast_bf16_detection_matches_the_cpu_flags() -> None:
    """oneDNN runs bf16 natively on AVX-512 (BW, VL, DQ), AVX-NE-CONVERT, AVX-512-bf16 or
    AMX-bf16 CPUs (PyTorch's ``mkldnn_bf16_device_check``)."""
    flags = _cpuinfo_flags()
    if flags is None or not ({"avx2", "avx512f"} & flags):
        pytest.skip("needs an x86 Linux machine (reads /proc/cpuinfo)")
    avx512_core = {"avx512bw", "avx512vl", "avx512dq"} <= flags
    native = {"avx_ne_convert", "avx512_bf16", "amx_bf16"} & flags
    assert cpu_has_fast_bf16() == (avx512_core or bool(native))


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_bf16_on_a_cpu_without_fast_bf16_warns_and_nothing_else_does(precision) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _learner(1, precision=precision)
    slow = [w for w in caught if "fast bfloat16" in str(w.message)]
    expected = precision == "bf16" and not cpu_has_fast_bf16()
    assert len(slow) == int(expected), [str(w.message) for w in caught]


def test_bad_arguments_are_named() -> None:
    actors = [make_actor(OBS, ACTION, KEYS, num_cells=(8,))]
    critics = [make_critic(OBS, ACTION, KEYS, num_cells=(8,))]
    with pytest.raises(ValueError, match="precision"):
        SACLearner(actors, critics, precision="fp16")
    with pytest.raises(ValueError, match="one critic per actor"):
        SACLearner(actors, critics * 2)
    with pytest.raises(TypeError, match="list of actors"):
        SACLearner(actors[0], critics[0])
    learner = SACLearner(actors, critics)
    with pytest.raises(ValueError, match=r"\[K=1, batch"):
        learner.update(_batch(2))


def test_compiled_learner_computes_what_the_eager_one_does() -> None:
    """``compile=True`` (networks and Adam) changes the kernels, not the arithmetic."""
    eager, _, _ = _learner(2)
    compiled, _, _ = _learner(2, compile=True)
    batch = _batch(2)
    for _ in range(2):
        torch.manual_seed(5)
        eager.update(batch)
        torch.manual_seed(5)
        compiled.update(batch)
    a, b = eager.seed(1).state_dict(), compiled.seed(1).state_dict()
    for name in ("actor", "critic", "target_critic", "log_alpha"):
        for x, y in zip(a[name], b[name], strict=True):
            torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)
    for x, y in zip(eager.pop_metrics(), compiled.pop_metrics(), strict=True):
        assert x == pytest.approx(y, rel=1e-4, abs=1e-5)

"""What transition noise does to E-SINDy's model and to the confidence ball, against the exact W*.

MountainCar's true dynamics lie in the span of its 28-column library: before gymnasium's clipping,
``v' = v + 0.0015 a - 0.0025 cos(3x)`` and ``x' = x + v'``, so the coefficient matrix ``W*``
is known exactly (:func:`w_star`). On random-policy episodes under each noise family
(:mod:`torchrl_oscar.envs.noise`) and scale, keeping only the transitions away from the clipping
(where ``s' = W* φ(s, a) + η`` holds exactly), this script measures, over repeated draws:

- E-SINDy (the run's settings: 20 bootstrap bags, STLSQ threshold 1e-3, ridge 1e-3, mean
  aggregation) — its selected support against ``W*``'s 7 terms and ``‖Ŵ − W*‖_F``;
- OSCAR's ball (``ConfidenceBall``, α = 1e-3) fed with E-SINDy's predictions as the training
  loop feeds it — ``m(W*) = max_i ‖W*_i − c_i‖²_{Λ+αI}`` and whether ``W*`` is inside at the
  paper's λ ∈ {0.01, 0.1, 1};
- Theorem 3.2's ball — the same ``ConfidenceBall`` fed with the predictions of an online ridge
  learner, radius ``σ_i² β(δ, ρ_i/σ_i²) + α‖W*_i‖²`` per row (δ = 0.1, ``ρ_i`` the learner's
  realised excess loss, ``σ_i`` the noise std) — whether it covers ``W*``.

Run: ``python scripts/noise_wstar.py [--reps 20] [--out docs/img/noise_wstar.png]``; it prints
the Markdown table of ``docs/noise.md``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from torchrl_oscar.envs.noise import TYPICAL_STEP, NoisyTransitions, TransitionNoise
from torchrl_oscar.modules import ConfidenceBall, SINDyDynamics, confidence_radius
from torchrl_oscar.tasks import get_task

FAMILIES = ("none", "gaussian", "uniform", "laplace", "student_t", "mixture")
SCALES = (0.1, 1.0)
EPISODES = (1, 3, 10)
LAMBDAS = (0.01, 0.1, 1.0)
DELTA = 0.1
ALPHA = 1e-3  # the ball's ridge (the paper's)
MAX_SPEED, MIN_X, MAX_X = 0.07, -1.2, 0.6
ROOT = Path(__file__).resolve().parents[1]


def library():
    """MountainCar's 28-column library on ``(x, v, a)``."""
    return get_task("mountaincar").library


def w_star() -> np.ndarray:
    """The exact ``[2, 28]`` coefficient matrix of gymnasium's unclipped update."""
    names = library().names(["x", "v", "a"])
    w = np.zeros((2, len(names)))
    col = {n: i for i, n in enumerate(names)}
    for row in (0, 1):  # v' = v + 0.0015 a - 0.0025 cos 3x; x' = x + v'
        w[row, col["v"]] = 1.0
        w[row, col["a"]] = 0.0015
        w[row, col["cos(3 x)"]] = -0.0025
    w[0, col["x"]] = 1.0
    return w


def features(s: np.ndarray, a: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return library()(torch.from_numpy(np.concatenate([s, a], axis=1))).double().numpy()


@dataclass
class Data:
    """Transitions of random-policy episodes; ``episode`` indexes them, ``exact`` marks the
    ones away from the clipping."""

    s: np.ndarray
    a: np.ndarray
    s_next: np.ndarray
    episode: np.ndarray
    exact: np.ndarray

    def first(self, n_episodes: int) -> Data:
        keep = (self.episode < n_episodes) & self.exact
        return Data(self.s[keep], self.a[keep], self.s_next[keep], self.episode[keep], keep[keep])


def collect(family: str, scale: float, n_episodes: int, seed: int) -> Data:
    """Random-policy episodes of MountainCarContinuous-v0 (999 steps) under the given noise.

    Noise seed ``seed``, reset seeds ``1000 seed + k``, actions ``U[-1, 1]`` (float32, as a
    TorchRL policy sends them) from ``default_rng([seed, 1])``.
    """
    env = gym.make("MountainCarContinuous-v0")
    if family != "none" and scale > 0:
        noise = TransitionNoise(family, scale, TYPICAL_STEP["mountaincar"], seed=seed)
        env = NoisyTransitions(env, "mountaincar", noise)
    rng = np.random.default_rng([seed, 1])
    rows = []
    for k in range(n_episodes):
        env.reset(seed=1000 * seed + k)
        done = False
        while not done:
            s = np.array(env.unwrapped.state, dtype=np.float64)
            a = rng.uniform(-1.0, 1.0, size=(1,)).astype(np.float32)
            _, _, term, trunc, _ = env.step(a)
            rows.append((*s, float(a[0]), *np.asarray(env.unwrapped.state, np.float64), k))
            done = term or trunc
    arr = np.asarray(rows)
    s, a, s_next, episode = arr[:, 0:2], arr[:, 2:3], arr[:, 3:5], arr[:, 5].astype(int)
    return Data(s, a, s_next, episode, unclipped(s, a, s_next))


def unclipped(s: np.ndarray, a: np.ndarray, s_next: np.ndarray) -> np.ndarray:
    """Transitions where neither gymnasium's clipping nor the re-clipping after the noise acted:
    the noise-free update is strictly inside (|v'| < 0.07, −1.2 < x' < 0.6) and so is the noisy
    next state (a clipped one would sit exactly on a bound)."""
    pre = features(s, a) @ w_star().T
    inside = lambda z: (np.abs(z[:, 1]) < MAX_SPEED) & (z[:, 0] > MIN_X) & (z[:, 0] < MAX_X)  # noqa: E731
    return inside(pre) & inside(s_next)


def fit_esindy(data: Data, seed: int) -> SINDyDynamics:
    """E-SINDy with the training run's settings (conf/algo/oscar.yaml, paper mountaincar)."""
    sindy = SINDyDynamics(
        library(),
        n_states=2,
        n_models=20,
        threshold=1e-3,
        ridge=1e-3,
        aggregation="mean",
        fitter="gram",
        bagging="bootstrap",
        seed=seed,
    )
    return sindy.fit(data.s, data.a, data.s_next)


def online_ridge_predictions(phi: np.ndarray, y: np.ndarray, block: int = 10) -> np.ndarray:
    """Online predictions of ``y`` ``[T, p]``: ridge (α = 1e-3) on the residual ``y − s`` fitted
    on the rows before each block of ``block`` rows ("next = current" before any data)."""
    prior = phi[:, 1:3]  # the library's x and v columns: predict s' = s before any data
    resid = y - prior
    d = phi.shape[1]
    gram, cross = ALPHA * np.eye(d), np.zeros((d, y.shape[1]))
    pred = np.empty_like(y)
    for start in range(0, phi.shape[0], block):
        rows = slice(start, start + block)
        theta = np.linalg.solve(gram, cross)
        pred[rows] = prior[rows] + phi[rows] @ theta
        gram += phi[rows].T @ phi[rows]
        cross += phi[rows].T @ resid[rows]
    return pred


def theorem_radius(rho: np.ndarray, sigma: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per row ``σ² β(δ, ρ/σ²) + α‖W*_i‖²`` (Theorem 3.2 for σ-scaled noise, Lemma 3.1's ball
    with ridge α); the limit ``2ρ + α‖W*_i‖²`` where σ = 0."""
    out = ALPHA * (w**2).sum(1)
    for i in range(len(rho)):
        r = max(float(rho[i]), 0.0)
        sig2 = float(sigma[i]) ** 2
        out[i] += sig2 * confidence_radius(DELTA, r / sig2) if sig2 > 0 else 2.0 * r
    return out


def theorem_ball(
    data: Data, family: str, scale: float
) -> tuple[np.ndarray, np.ndarray, ConfidenceBall]:
    """Theorem 3.2's ball on ``data``: ``ConfidenceBall`` (ridge α) fed with the online ridge
    learner's predictions. Returns ``(m_i(W*), radius_i, ball)`` per state row."""
    w = w_star()
    phi = features(data.s, data.a)
    pred = online_ridge_predictions(phi, data.s_next)
    rho = ((data.s_next - pred) ** 2).sum(0) - ((data.s_next - phi @ w.T) ** 2).sum(0)
    sigma = (scale if family != "none" else 0.0) * np.asarray(TYPICAL_STEP["mountaincar"])
    ball = ConfidenceBall(phi.shape[1], 2, ridge=ALPHA)
    ball.update(torch.from_numpy(phi), torch.from_numpy(pred))
    return ball.mahalanobis_sq(torch.from_numpy(w)).numpy(), theorem_radius(rho, sigma, w), ball


def measure(data: Data, family: str, scale: float, seed: int) -> dict:
    """Every number of one table cell, for one draw of data."""
    w = w_star()
    phi = features(data.s, data.a)
    w_hat = fit_esindy(data, seed).coefficients.numpy()
    active, true = w_hat != 0, w != 0
    # OSCAR's ball: fed with the model's predictions on the same data (as dyna.py does)
    ball = ConfidenceBall(phi.shape[1], 2, ridge=ALPHA)
    ball.update(torch.from_numpy(phi), torch.from_numpy(phi @ w_hat.T))
    m_star = float(ball.mahalanobis_sq(torch.from_numpy(w)).max())
    m_thm, radius, _ = theorem_ball(data, family, scale)
    return {
        "n": phi.shape[0],
        "active": active.sum(1),
        "hits": int((active & true).sum()),
        "extra": int((active & ~true).sum()),
        "exact_support": bool((active == true).all()),
        "err": float(np.linalg.norm(w_hat - w)),
        "m_star": m_star,
        "in_ball": [m_star <= lam for lam in LAMBDAS],
        "radius": radius,
        "covered": bool((m_thm <= radius).all()),
    }


def run(reps: int, families=FAMILIES, scales=SCALES, episodes=EPISODES) -> list[dict]:
    """One row per (family, scale, episodes): rates and medians over ``reps`` draws."""
    rows = []
    for family in families:
        for scale in (0.0,) if family == "none" else scales:
            cells: dict[int, list[dict]] = {k: [] for k in episodes}
            for rep in range(reps):
                data = collect(family, scale, max(episodes), seed=rep)
                for k in episodes:
                    cells[k].append(measure(data.first(k), family, scale, seed=rep))
            for k in episodes:
                ms = cells[k]
                rows.append(
                    {
                        "family": family,
                        "scale": scale,
                        "episodes": k,
                        "reps": reps,
                        "n": int(np.median([m["n"] for m in ms])),
                        "active": np.median([m["active"] for m in ms], axis=0),
                        "hits": float(np.mean([m["hits"] for m in ms])),
                        "extra": float(np.mean([m["extra"] for m in ms])),
                        "exact_support": float(np.mean([m["exact_support"] for m in ms])),
                        "err": float(np.median([m["err"] for m in ms])),
                        "m_star": float(np.median([m["m_star"] for m in ms])),
                        "in_ball": [
                            float(np.mean([m["in_ball"][j] for m in ms])) for j in (0, 1, 2)
                        ],
                        "radius": np.median([m["radius"] for m in ms], axis=0),
                        "covered": float(np.mean([m["covered"] for m in ms])),
                    }
                )
    return rows


def markdown(rows: list[dict]) -> str:
    head = (
        "| family | scale | episodes | exact transitions | active terms x′, v′ (median) "
        "| true terms found (of 7) | extra terms | exact support | ‖Ŵ − W*‖_F (median) "
        "| m(W*) OSCAR ball (median) | W* in ball at λ = 0.01 / 0.1 / 1 "
        "| Thm 3.2 radius x, v (median) | Thm 3.2 covers W* |\n" + "|---" * 13 + "|"
    )
    lines = [head]
    for r in rows:
        lam = " / ".join(f"{v:.0%}" for v in r["in_ball"])
        rad = ", ".join(f"{v:.2g}" for v in r["radius"])
        lines.append(
            f"| {r['family']} | {r['scale']:g} | {r['episodes']} | {r['n']} | "
            f"{r['active'][0]:g}, {r['active'][1]:g} | "
            f"{r['hits']:.2f} | {r['extra']:.1f} | {r['exact_support']:.0%} | {r['err']:.3g} | "
            f"{r['m_star']:.2g} | {lam} | {rad} | {r['covered']:.0%} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for family in FAMILIES:
        for scale, style in ((0.0, "-"), (SCALES[0], "--"), (SCALES[1], "-")):
            sel = [r for r in rows if r["family"] == family and r["scale"] == scale]
            if not sel or (family == "none") != (scale == 0.0):
                continue
            label = family if family == "none" else f"{family}, scale {scale:g}"
            marker = "o" if scale == SCALES[1] else "s"
            kw = dict(ls=style, marker=marker, label=label, color="k" if family == "none" else None)
            x = [r["episodes"] for r in sel]
            axes[0].plot(x, [r["err"] for r in sel], **kw)
            axes[1].plot(x, [r["extra"] for r in sel], **kw)
            axes[2].plot(x, [r["m_star"] for r in sel], **kw)
    for lam in LAMBDAS:
        axes[2].axhline(lam, color="grey", lw=0.8, ls=":")
    titles = (
        "‖Ŵ − W*‖_F (median)",
        "extra terms selected (mean; W* has 7)",
        "m(W*) in OSCAR's ball (median); λ dotted",
    )
    for ax, title in zip(axes, titles, strict=True):
        ax.set_xscale("log")
        ax.set_xticks(EPISODES, [str(k) for k in EPISODES])
        ax.set_xlabel("random-policy episodes")
        ax.set_title(title, fontsize=10)
    axes[0].set_yscale("log")
    axes[2].set_yscale("log")
    axes[0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=20)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "noise_wstar.png")
    args = parser.parse_args()
    start = time.perf_counter()
    rows = run(args.reps)
    print(markdown(rows))
    plot(rows, args.out)
    print(
        f"\n{len(rows)} cells x {args.reps} draws in {time.perf_counter() - start:.0f} s; "
        f"plot: {args.out}"
    )


if __name__ == "__main__":
    main()

"""SINDy dynamics ``s' = W φ(s, a)``: fitted by E-SINDy (pysindy or Gram), predicted in torch."""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_oscar.library import FeatureLibrary
from torchrl_oscar.modules import gram as _gram
from torchrl_oscar.seeding import numpy_global_seed

__all__ = ["SINDyDynamics", "check_transitions", "predict_next"]

Aggregation = Literal["median", "mean"]
Fitter = Literal["pysindy", "gram"]
Bagging = Literal["bootstrap", "poisson"]
_FITTERS = ("pysindy", "gram")
_BAGGINGS = ("bootstrap", "poisson")


def check_transitions(
    obs: torch.Tensor | np.ndarray,
    action: torch.Tensor | np.ndarray,
    next_obs: torch.Tensor | np.ndarray,
    *,
    n_states: int,
    n_actions: int,
    min_transitions: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate a batch of transitions and return them as float64 ``[N, ·]`` arrays.

    Raises:
        ValueError: on a width that does not match, mismatched lengths, too few rows, or
            non-finite values (the message says how many rows are affected).
    """
    arrays = {}
    for name, value, width in (
        ("obs", obs, n_states),
        ("action", action, n_actions),
        ("next_obs", next_obs, n_states),
    ):
        arr = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
        arr = arr.astype(np.float64, copy=False)
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.ndim != 2 or arr.shape[1] != width:
            raise ValueError(f"{name} must have shape [N, {width}], got {tuple(arr.shape)}")
        arrays[name] = arr
    lengths = {k: v.shape[0] for k, v in arrays.items()}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"obs, action and next_obs must have the same length, got {lengths}")
    n = lengths["obs"]
    if n < min_transitions:
        raise ValueError(
            f"too little data to fit: {n} transitions, need at least {min_transitions} "
            "(one per library column)"
        )
    for name, arr in arrays.items():
        bad = int((~np.isfinite(arr)).any(axis=1).sum())
        if bad:
            raise ValueError(
                f"{name} has {bad} of {n} rows with NaN or Inf; drop them before fitting"
            )
    return arrays["obs"], arrays["action"], arrays["next_obs"]


def predict_next(
    library: FeatureLibrary, obs: torch.Tensor, action: torch.Tensor, weights: torch.Tensor
) -> torch.Tensor:
    """``W φ(s, a)`` batched: one shared ``W`` ``[p, d]`` or per-sample ``[..., p, d]``.

    Args:
        library: the feature library on ``cat(s, a)``.
        obs: ``[..., p_S]`` states.
        action: ``[..., p_A]`` actions.
        weights: coefficient matrix or matrices.

    Returns:
        ``[..., p_S]`` next states in the dtype of ``obs``.
    """
    features = library(torch.cat([obs, action.to(obs.dtype)], dim=-1))
    w = weights.to(features.dtype)
    if w.ndim == 2:
        return features @ w.mT
    return (w @ features.unsqueeze(-1)).squeeze(-1)


def _chain(digest: bytes, rows: np.ndarray) -> bytes:
    """One link of the fingerprint of the rows held by the online statistics."""
    return hashlib.blake2b(digest + np.ascontiguousarray(rows).tobytes(), digest_size=32).digest()


class SINDyDynamics(TensorDictModuleBase):
    """Sparse discrete-time dynamics ``s' = W φ(s, a)`` as a TensorDict module.

    :meth:`fit` runs Ensemble-SINDy (bagged STLSQ) on real transitions; the forward pass
    evaluates the torch library and the coefficient matrix, batched, never calling pysindy.

    Two fitters give the same models. ``"pysindy"`` runs pysindy 2.1's ``EnsembleOptimizer``
    on the data (cost grows with ``N``). ``"gram"`` (:mod:`torchrl_oscar.modules.gram`) keeps
    per-bag square-root Gram factors of ``[φ | s′]`` and runs the same STLSQ on them: with
    ``bagging="bootstrap"`` it replays pysindy's bootstrap draws (same bags, same terms,
    coefficients equal to ~1e-9); with ``bagging="poisson"`` every transition gets Poisson(1)
    weights per bag once, the statistics are kept between fits (:meth:`partial_fit`, or
    :meth:`fit` on data that extends the data already seen) and a refit costs
    ``O(bags · d³)`` plus the new rows.

    Args:
        library: the torch feature library on ``cat(s, a)``.
        n_states: state width ``p_S``; the action width is ``library.n_inputs - n_states``.
        n_models: number of bootstrap bags (the paper: 20).
        threshold: STLSQ threshold (the paper: 1e-3).
        ridge: STLSQ ridge ``alpha`` (the paper: 1e-3).
        aggregation: how bag coefficients are combined, ``"median"`` (paper) or ``"mean"``.
        max_iter: STLSQ iterations.
        seed: seed of the bootstrap; the ``k``-th fit uses ``SeedSequence([seed, k])``
            (``"poisson"``: the weights of row block ``j`` use ``SeedSequence([seed, j])``).
        fitter: ``"pysindy"`` or ``"gram"`` (see above).
        bagging: the Gram fitter's bags, ``"bootstrap"`` (pysindy's draws, recomputed every
            fit) or ``"poisson"`` (online, kept between fits). pysindy always bootstraps.
        unbias: refit each bag's selected terms by plain least squares (pysindy's default).
        input_names: names of the inputs for equations (default ``x0, x1, ...``).
        in_keys: ``(observation, action)`` keys read by the forward pass.
        out_key: where the predicted next observation is written.

    Examples:
        >>> from torchrl_oscar.library import polynomial_fourier_library
        >>> sindy = SINDyDynamics(polynomial_fourier_library(3), n_states=2)
        >>> s = torch.rand(500, 2); a = torch.rand(500, 1)
        >>> _ = sindy.fit(s, a, s + 0.1 * a)
        >>> sindy.coefficients.shape
        torch.Size([2, 28])
    """

    def __init__(
        self,
        library: FeatureLibrary,
        n_states: int,
        *,
        n_models: int = 20,
        threshold: float = 1e-3,
        ridge: float = 1e-3,
        aggregation: Aggregation = "median",
        max_iter: int = 20,
        seed: int = 0,
        fitter: Fitter = "pysindy",
        bagging: Bagging = "bootstrap",
        unbias: bool = True,
        input_names: Sequence[str] | None = None,
        in_keys: Sequence[NestedKey] = ("observation", "action"),
        out_key: NestedKey = ("next", "observation"),
    ) -> None:
        super().__init__()
        if not 0 < n_states < library.n_inputs:
            raise ValueError(
                f"n_states={n_states} does not fit a library of input width {library.n_inputs} "
                "(needs 0 < n_states < n_inputs; the rest are actions)"
            )
        if aggregation not in ("median", "mean"):
            raise ValueError(f"aggregation must be 'median' or 'mean', got {aggregation!r}")
        if fitter not in _FITTERS:
            raise ValueError(f"fitter must be one of {_FITTERS}, got {fitter!r}")
        if bagging not in _BAGGINGS:
            raise ValueError(f"bagging must be one of {_BAGGINGS}, got {bagging!r}")
        if fitter == "pysindy" and bagging != "bootstrap":
            raise ValueError(
                f"fitter='pysindy' only bootstraps; bagging={bagging!r} needs fitter='gram'"
            )
        if n_models < 1:
            raise ValueError(f"n_models must be >= 1, got {n_models}")
        if threshold < 0 or ridge < 0:
            raise ValueError(f"threshold and ridge must be >= 0, got {threshold}, {ridge}")
        if input_names is not None and len(input_names) != library.n_inputs:
            raise ValueError(
                f"input_names has {len(input_names)} names for {library.n_inputs} inputs"
            )
        self.library = library
        self.n_states = int(n_states)
        self.n_actions = library.n_inputs - self.n_states
        self.n_models = int(n_models)
        self.threshold = float(threshold)
        self.ridge = float(ridge)
        self.aggregation: Aggregation = aggregation
        self.max_iter = int(max_iter)
        self.seed = int(seed)
        self.fitter: Fitter = fitter
        self.bagging: Bagging = bagging
        self.unbias = bool(unbias)
        self.input_names = list(input_names) if input_names is not None else None
        self.in_keys = list(in_keys)
        self.out_keys = [out_key]
        d = library.n_features
        self.register_buffer("coefficients", torch.zeros(self.n_states, d, dtype=torch.float64))
        self.register_buffer(
            "bag_coefficients", torch.zeros(self.n_models, self.n_states, d, dtype=torch.float64)
        )
        self.register_buffer("n_fits", torch.zeros((), dtype=torch.long))
        if self.online:
            # Online statistics, saved with the module so a resumed run continues exactly:
            # factors of [φ | s′] per bag, the rows they hold, and a fingerprint of those rows
            # (a hash chain over full blocks plus the last partial block kept verbatim).
            m = d + self.n_states
            width = 2 * self.n_states + self.n_actions
            f64 = torch.float64
            self.register_buffer("gram_factors", torch.zeros(self.n_models, m, m, dtype=f64))
            self.register_buffer("gram_weight_sums", torch.zeros(self.n_models, dtype=f64))
            self.register_buffer("gram_rows", torch.zeros((), dtype=torch.long))
            self.register_buffer("gram_digest", torch.zeros(32, dtype=torch.uint8))
            self.register_buffer("gram_tail", torch.zeros(_gram.POISSON_BLOCK, width, dtype=f64))

    # ------------------------------------------------------------------ fitting
    @property
    def n_features(self) -> int:
        """Number of library columns ``d``."""
        return self.library.n_features

    @property
    def online(self) -> bool:
        """Whether statistics are kept between fits (``fitter="gram"``, ``bagging="poisson"``)."""
        return self.fitter == "gram" and self.bagging == "poisson"

    @property
    def is_fitted(self) -> bool:
        """Whether :meth:`fit` has been called (or a fitted state loaded)."""
        return int(self.n_fits) > 0

    def fit(
        self,
        obs: torch.Tensor | np.ndarray,
        action: torch.Tensor | np.ndarray,
        next_obs: torch.Tensor | np.ndarray,
    ) -> SINDyDynamics:
        """Fit E-SINDy on transitions ``(s, a, s')``, each ``[N, width]``.

        ``"pysindy"``: a fresh pysindy optimizer is built for every call (pysindy's
        ``EnsembleOptimizer`` keeps appending to ``coef_list`` across fits, which would mix
        stale models). Gram with ``"bootstrap"``: the statistics of pysindy's bags are built
        from scratch. Gram with ``"poisson"``: when the data begin with exactly the rows
        already held (the training loop passes all real data, oldest first), only the new rows
        are added; otherwise the statistics are rebuilt from these data.
        """
        s, a, s_next = check_transitions(
            obs,
            action,
            next_obs,
            n_states=self.n_states,
            n_actions=self.n_actions,
            min_transitions=self.n_features,
        )
        if self.fitter == "gram":
            if self.online:
                rows = np.concatenate([s, a, s_next], axis=1)
                if not self._holds_prefix_of(rows):
                    self._reset_statistics()
                self._add_rows(rows[int(self.gram_rows) :])
                return self._solve_online()
            seed = np.random.SeedSequence([self.seed, int(self.n_fits)]).generate_state(1)[0]
            stats = _gram.GramStatistics(self.n_features, self.n_states, self.n_models)
            counts = _gram.pysindy_bootstrap_counts(s.shape[0], self.n_models, int(seed))
            stats.add(self._features(s, a), s_next, counts.T)
            return self._set_bags(self._solve(stats))
        return self._fit_pysindy(s, a, s_next)

    def partial_fit(
        self,
        obs: torch.Tensor | np.ndarray,
        action: torch.Tensor | np.ndarray,
        next_obs: torch.Tensor | np.ndarray,
    ) -> SINDyDynamics:
        """Add new transitions to the online statistics and refit (``"poisson"`` only).

        Equivalent to :meth:`fit` on all transitions seen so far followed by these.
        """
        if not self.online:
            raise RuntimeError(
                f"partial_fit needs fitter='gram' and bagging='poisson', got "
                f"fitter={self.fitter!r}, bagging={self.bagging!r}"
            )
        s, a, s_next = check_transitions(
            obs, action, next_obs, n_states=self.n_states, n_actions=self.n_actions
        )
        if int(self.gram_rows) + s.shape[0] < self.n_features:
            raise ValueError(
                f"too little data to fit: {int(self.gram_rows) + s.shape[0]} transitions in "
                f"all, need at least {self.n_features} (one per library column)"
            )
        self._add_rows(np.concatenate([s, a, s_next], axis=1))
        return self._solve_online()

    # ------------------------------------------------------------ Gram fitter
    def _features(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            x = torch.from_numpy(np.concatenate([s, a], axis=1))
            return self.library(x).to(torch.float64).cpu().numpy()

    def _solve(self, stats: _gram.GramStatistics) -> np.ndarray:
        return stats.solve(
            threshold=self.threshold, alpha=self.ridge, max_iter=self.max_iter, unbias=self.unbias
        )

    def _set_bags(self, bags: np.ndarray) -> SINDyDynamics:
        coef = _gram.aggregate(bags, self.aggregation)
        dtype, device = self.coefficients.dtype, self.coefficients.device
        self.coefficients.copy_(torch.from_numpy(coef).to(device, dtype))
        self.bag_coefficients.copy_(torch.from_numpy(bags).to(device, dtype))
        self.n_fits += 1
        return self

    def _reset_statistics(self) -> None:
        for name in ("gram_factors", "gram_weight_sums", "gram_rows", "gram_digest", "gram_tail"):
            getattr(self, name).zero_()

    def _holds_prefix_of(self, rows: np.ndarray) -> bool:
        """Whether the rows held so far are exactly the first rows of ``rows``."""
        held = int(self.gram_rows)
        if held > rows.shape[0]:
            return False
        full = held - held % _gram.POISSON_BLOCK
        digest = bytes(32)
        for start in range(0, full, _gram.POISSON_BLOCK):
            digest = _chain(digest, rows[start : start + _gram.POISSON_BLOCK])
        tail = self.gram_tail[: held - full].cpu().numpy()
        return digest == bytes(self.gram_digest.tolist()) and np.array_equal(rows[full:held], tail)

    def _add_rows(self, rows: np.ndarray) -> None:
        """Add ``[s | a | s′]`` rows to the statistics and to the fingerprint."""
        if rows.shape[0] == 0:
            return
        held = int(self.gram_rows)
        p, q = self.n_states, self.n_actions
        stats = _gram.GramStatistics(self.n_features, p, self.n_models)
        stats.factors = self.gram_factors.cpu().numpy().copy()
        stats.weight_sums = self.gram_weight_sums.cpu().numpy().copy()
        stats.n_rows = held
        weights = _gram.poisson_weights(held, held + rows.shape[0], self.n_models, self.seed)
        stats.add(self._features(rows[:, :p], rows[:, p : p + q]), rows[:, p + q :], weights)
        # fingerprint: hash every completed block, keep the partial one
        block = _gram.POISSON_BLOCK
        pending = np.concatenate([self.gram_tail[: held % block].cpu().numpy(), rows])
        digest = bytes(self.gram_digest.tolist())
        n_done = pending.shape[0] - pending.shape[0] % block
        for start in range(0, n_done, block):
            digest = _chain(digest, pending[start : start + block])
        self.gram_factors.copy_(torch.from_numpy(stats.factors))
        self.gram_weight_sums.copy_(torch.from_numpy(stats.weight_sums))
        self.gram_rows.fill_(stats.n_rows)
        self.gram_digest.copy_(torch.tensor(list(digest), dtype=torch.uint8))
        self.gram_tail.zero_()
        self.gram_tail[: pending.shape[0] - n_done] = torch.from_numpy(pending[n_done:])

    def _solve_online(self) -> SINDyDynamics:
        stats = _gram.GramStatistics(self.n_features, self.n_states, self.n_models)
        stats.factors = self.gram_factors.cpu().numpy()
        stats.n_rows = int(self.gram_rows)
        return self._set_bags(self._solve(stats))

    # --------------------------------------------------------- pysindy fitter
    def _fit_pysindy(self, s: np.ndarray, a: np.ndarray, s_next: np.ndarray) -> SINDyDynamics:
        import pysindy as ps

        aggregator = None if self.aggregation == "median" else (lambda c: np.mean(c, axis=0))
        optimizer = ps.EnsembleOptimizer(
            ps.STLSQ(
                threshold=self.threshold,
                alpha=self.ridge,
                max_iter=self.max_iter,
                unbias=self.unbias,
            ),
            bagging=True,
            n_models=self.n_models,
            ensemble_aggregator=aggregator,
        )
        model = ps.DiscreteSINDy(optimizer=optimizer, feature_library=self.library.to_pysindy())
        seed = np.random.SeedSequence([self.seed, int(self.n_fits)]).generate_state(1)[0]
        with numpy_global_seed(int(seed)), warnings.catch_warnings():
            warnings.filterwarnings("ignore", module="pysindy")
            warnings.filterwarnings("ignore", message=".*[Ii]ll-conditioned.*")
            model.fit(s, t=1, x_next=s_next, u=a)
        coef = np.asarray(model.coefficients(), dtype=np.float64)
        bags = np.asarray(optimizer.coef_list, dtype=np.float64)
        if coef.shape != tuple(self.coefficients.shape) or bags.shape[0] != self.n_models:
            raise RuntimeError(
                f"pysindy returned coefficients of shape {coef.shape} and {bags.shape[0]} bags; "
                f"expected {tuple(self.coefficients.shape)} and {self.n_models}"
            )
        self.coefficients.copy_(torch.from_numpy(coef))
        self.bag_coefficients.copy_(torch.from_numpy(bags))
        self.n_fits += 1
        return self

    # --------------------------------------------------------------- inspection
    @property
    def feature_names(self) -> list[str]:
        """Library column names, from ``input_names`` when given."""
        return self.library.names(self.input_names)

    @property
    def n_active_terms(self) -> int:
        """Number of non-zero coefficients in ``W``."""
        return int((self.coefficients != 0).sum())

    def equations(self, precision: int = 3) -> list[str]:
        """The discovered update equations, one readable line per state component."""
        inputs = self.input_names or [f"x{i}" for i in range(self.library.n_inputs)]
        names = self.feature_names
        lines = []
        for i, row in enumerate(self.coefficients.tolist()):
            terms = [
                f"{c:.{precision}g}" + ("" if name == "1" else f" {name}")
                for c, name in zip(row, names, strict=True)
                if c != 0
            ]
            lines.append(f"{inputs[i]}' = " + (" + ".join(terms) if terms else "0"))
        return lines

    # --------------------------------------------------------------- prediction
    def predict(
        self, obs: torch.Tensor, action: torch.Tensor, coefficients: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``W φ(s, a)`` for any leading batch; ``coefficients`` may be ``[..., p, d]``.

        Args:
            obs: ``[..., p_S]`` states.
            action: ``[..., p_A]`` actions.
            coefficients: optional per-sample models (defaults to the fitted ``W``).
        """
        if coefficients is None and not self.is_fitted:
            raise RuntimeError("SINDyDynamics.predict called before fit (W is still all zeros)")
        if obs.shape[-1] != self.n_states or action.shape[-1] != self.n_actions:
            raise ValueError(
                f"expected obs [..., {self.n_states}] and action [..., {self.n_actions}], got "
                f"{tuple(obs.shape)} and {tuple(action.shape)}"
            )
        weights = self.coefficients if coefficients is None else coefficients
        return predict_next(self.library, obs, action, weights)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``W φ(s, a)`` under ``out_key``."""
        obs, action = (tensordict.get(k) for k in self.in_keys)
        tensordict.set(self.out_keys[0], self.predict(obs, action))
        return tensordict

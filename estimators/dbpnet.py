"""DBPnet: the paper's damper-characteristics-based Bayesian physics-informed network (Algorithm 1).

Network (sections "Bayesian Physics-Informed Neural Network" and "Damper-Characteristic Physics
Conditioning Embedding"):

* DPC encoder (point weights): ``Delta x_t = x_t - x_{t-1}``, ``D_t = MLP_D([Delta x_t, x_t])``,
  ``g_t = sigmoid(MLP_g(x_t))``, ``[gamma_t, beta_t] = Linear(g_t * D_t)``, one (gamma, beta) pair
  per hidden layer. The last Linear is zero-initialised and gamma is written ``1 + Linear(...)[gamma]``,
  so at initialisation gamma = 1 and beta = 0 exactly (the modulation is the identity) while the
  Linear's own gradient, ``(g_t * D_t)`` times the upstream gradient, is non-zero from the first
  step. Delta x is divided by its training-set std per channel (a fixed buffer): at 100 Hz the
  raw differences are about 100x smaller than x_t, and the rescaling is absorbed by MLP_D's first
  layer, so the model class is unchanged.
* Main network: mean-field Gaussian weights (:mod:`estimators.bayes`), hidden layers
  ``h <- (gamma_t * Act(W h + b) + beta_t) * H`` with NS-Dropout ``H = sigmoid(eps)/2 + 1/2``,
  ``eps ~ N(0, sigma_n^2)``, then a Bayesian linear output layer.

Loss per mini-batch B (Algorithm 1, line 22), on loads standardised by the training targets:
``(1/K) sum_k (w_d L_d / |B| + w_p L_p / |B|) + KL(Q || P) / |D|``, K weight samples per mini-batch,
L_p from the SLLM (:mod:`estimators.physics`), KL in closed form summed over all weights, |D|
the training-set size.

Loss weights: read ``w_d L_d`` as the Gaussian negative log-likelihood of the standardised loads,
``w_d = 1 / (2 sigma_u^2)``, so w_d against ``w_p = 1`` and KL(Q || P) / |D| sets how much the data
term counts. Initial rho: ``sigma = ln(1 + e^rho0)``; Adam moves every rho by about the learning rate
per step, so the sigmas then settle where the likelihood and the KL balance.

Defaults ``w_d``, ``rho0`` and ``ns_sigma``: chosen by the benchmark's hyperparameter search on the
validation split (:mod:`benchmark.search`; never on test), ``bench run --scenario emergency --preset
default --estimators dbpnet --seeds 1 --search-trials 8`` (default-preset emergency data, inputs ``full``,
Optuna TPE seed 0, 8 trials of at most 8 epochs / 3 min each on a loaded 2-core machine, so the 3 min cap
bound): the best trial, validation RMSE 134.6 N, had w_d = 6.75 (sigma_u = 0.27 of the target std),
rho0 = -6.68 (sigma 1.3e-3) and ns_sigma = 1.62 (rounded here), with 4 hidden layers of 64 and lr 3.3e-3
(``hidden`` and ``lr`` are the shared defaults of :class:`estimators.training.NetConfig`, not changed here;
the benchmark searches all of them per run anyway). The other trials scored 147-177 N.

Prediction (Phase III): S weight samples give ``mean = (1/S) sum_s u~(s)`` and
``std^2 = (1/S) sum_s (u~(s) - mean)^2``; ``std`` is therefore the model's (epistemic) spread over
the weight posterior and the NS-Dropout noise, as in the paper: the loss has no learned noise
scale, so no aleatoric term is added. How it is fast (:meth:`estimators.bayes.BayesMLP.forward`),
and why it is still the same model:

* the DPC encoder has point weights, so it runs once per row, not once per sample;
* batches (``predict``): the S weight sets are drawn once per chunk of 1024 rows and applied as
  one batched matmul over the sample axis (Algorithm 1 shares theta^(s) between the rows of a
  batch too); the NS-Dropout factors are drawn as one (S, width) tensor per layer and chunk,
  shared by the rows like theta^(s), and folded into the next layer's weights; activations are
  updated in place under ``torch.inference_mode``, float32. Every row's S outputs are still
  i.i.d. draws of (theta, H), so its mean and std estimate the same predictive distribution;
  only different rows of one chunk are no longer independent of each other. Training keeps one
  NS-Dropout factor per row and unit;
* single rows (``online()``): the S weight sets and NS-Dropout factors of ``predict``'s first chunk,
  drawn once when the server is made and folded into the weights (:class:`DrawnNetwork`), then one
  row is a few numpy float32 matmuls: the numbers ``predict`` gives a row of its first 1024 (float32
  rounding), the same predictive distribution for later rows; no draws and no pandas per row.

Ablations: ``physics_loss=False`` drops w_p L_p; ``bayesian=False`` uses point weights and no
NS-Dropout (K = S = 1, no KL, ``std`` None); ``dpc=False`` removes the encoder (gamma = 1, beta = 0).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from estimators.base import register
from estimators.bayes import BayesMLP
from estimators.features import InputSpec
from estimators.online import RowReader, check_finite
from estimators.training import Batch, PINNConfig, pinn_loss
from estimators.variational import VariationalEstimator, VIConfig


@dataclass(frozen=True)
class DBPnetConfig(VIConfig, PINNConfig):
    """DBPnet: the VI settings, loss weights w_d and w_p, NS-Dropout, DPC sizes and the ablation switches."""

    w_d: float = 6.75  # from the search on validation (module docstring)
    rho0: float = -6.68  # from the search on validation (module docstring)
    ns_sigma: float = 1.62  # sigma_n of NS-Dropout, from the search on validation (module docstring)
    dpc_hidden: int = 64  # hidden width of MLP_D and MLP_g
    dpc_dim: int = 32  # width of D_t and g_t
    bayesian: bool = True
    dpc: bool = True


class DPC(nn.Module):
    """Damper-characteristic physics conditioning: (gamma, beta) per hidden layer from x_t and x_{t-1}."""

    def __init__(self, n_in: int, widths: tuple[int, ...], hidden: int, dim: int, activation: str) -> None:
        super().__init__()
        act = {"relu": nn.ReLU, "tanh": nn.Tanh, "silu": nn.SiLU}[activation]
        self.mlp_d = nn.Sequential(nn.Linear(2 * n_in, hidden), act(), nn.Linear(hidden, dim))
        self.mlp_g = nn.Sequential(nn.Linear(n_in, hidden), act(), nn.Linear(hidden, dim))
        self.film = nn.Linear(dim, 2 * sum(widths))
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)
        self.widths = widths
        self.register_buffer("dx_scale", torch.ones(n_in))

    def forward(self, x: torch.Tensor, x_prev: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        dx = (x - x_prev) / self.dx_scale
        d = self.mlp_d(torch.cat([dx, x], dim=-1))
        g = torch.sigmoid(self.mlp_g(x))
        gammas_betas = self.film(g * d)
        n = sum(self.widths)
        gammas = torch.split(gammas_betas[..., :n], self.widths, dim=-1)
        betas = torch.split(gammas_betas[..., n:], self.widths, dim=-1)
        return [(1.0 + gm, bt) for gm, bt in zip(gammas, betas, strict=True)]


class DBPnetNetwork(nn.Module):
    """The DPC encoder (or None) and the conditioned Bayesian MLP."""

    def __init__(self, n_in: int, c: DBPnetConfig, n_out: int = 4) -> None:
        super().__init__()
        self.mlp = BayesMLP(n_in, c.hidden, n_out, bayesian=c.bayesian, activation=c.activation, prior_std=c.prior_std,
                            rho0=c.rho0, ns_sigma=c.ns_sigma if c.bayesian else None)
        self.dpc = DPC(n_in, c.hidden, c.dpc_hidden, c.dpc_dim, c.activation) if c.dpc else None

    def forward(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int, generator: torch.Generator | None,
                mode: str = "train") -> torch.Tensor:
        """(S, B, n_out) outputs (standardised loads); ``mode`` as in :meth:`BayesMLP.forward`."""
        film = self.dpc(x, x_prev) if self.dpc is not None else None
        return self.mlp(x, n_samples, generator, film, mode)


@register
class DBPnet(VariationalEstimator):
    """The paper's DBPnet (module docstring): mean-field BNN + NS-Dropout + DPC, physics-informed VI."""

    name = "dbpnet"
    config_class = DBPnetConfig
    config: DBPnetConfig

    def _build(self, n_in: int) -> nn.Module:
        return DBPnetNetwork(n_in, self.config)

    def _on_built(self, data: dict[str, torch.Tensor | None]) -> None:
        if self.net_.dpc is not None:
            dx_std = (data["x"] - data["x_prev"]).std(dim=0)
            self.net_.dpc.dx_scale.copy_(torch.where(dx_std > 1e-6, dx_std, torch.ones_like(dx_std)))

    def _forward(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int, generator: torch.Generator | None,
                 training: bool) -> torch.Tensor:
        return self._draws(x, x_prev, n_samples, generator, "train" if training else "batch")

    def _draws(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int, generator: torch.Generator | None,
               mode: str) -> torch.Tensor:
        """The network's S draws in ``mode`` (:meth:`BayesMLP.forward`): what the loss ("train") and the predictive
        mean and std (``_std``; "batch", "local") are computed from, batch and online alike."""
        return self.net_(x, x_prev, n_samples, generator, mode)

    def _sample_loss(self, out: torch.Tensor, batch: Batch) -> torch.Tensor:
        return pinn_loss(out, batch, self.config.w_d, self.config.w_p)

    def online(self, spec: InputSpec | None = None) -> "OnlineDBPnet":
        """A sample-by-sample predictor that keeps x_{t-1} itself (see :class:`OnlineDBPnet`); ``spec``: the config's input set."""
        self._check_fitted()
        return OnlineDBPnet(self, spec or self.input_spec())

    def _online(self) -> "OnlineDBPnet":
        """The hook of :func:`estimators.online.online`."""
        return self.online()


def _numpy_activation(name: str) -> Callable[[np.ndarray], np.ndarray]:
    """The in-place numpy twin of :data:`estimators.bayes.INPLACE_ACTIVATIONS` ``[name]`` (float32 arrays)."""
    if name == "relu":
        return lambda z: np.maximum(z, 0.0, out=z)
    if name == "tanh":
        return lambda z: np.tanh(z, out=z)
    if name == "silu":
        return lambda z: np.multiply(z, _sigmoid(z.copy()), out=z)
    raise ValueError(f"unknown activation '{name}'")


def _sigmoid(z: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-z)) in place."""
    np.negative(z, out=z)
    np.exp(z, out=z)
    z += 1.0
    return np.reciprocal(z, out=z)


class DrawnNetwork:
    """A fitted :class:`DBPnetNetwork` with the S weight sets and NS-Dropout factors that ``predict``'s "batch" mode
    draws for its first chunk (generator seeded ``seed`` as ``predict`` seeds it), drawn once and folded into the
    weights, ``W'_k = diag(H_{k-1}) W_k``; the DPC encoder's point weights alongside. A call evaluates one row in
    numpy float32: the DPC's FiLM pairs, the first layer as one matmul over all S sets (its input is the same row),
    the others as S stacked matmuls. Called like the network (``n_samples``, ``generator`` and ``mode`` ignored), on
    CPU tensors, returning the (S, 1, n_out) draws as a tensor; ``mlp`` is the network's, for ``stochastic``."""

    def __init__(self, net: DBPnetNetwork, n_samples: int, seed: int) -> None:
        mlp = net.mlp
        self.mlp = mlp
        gen = torch.Generator(device=next(net.parameters()).device).manual_seed(seed)
        n = n_samples if mlp.stochastic else 1
        self._act = _numpy_activation(mlp.activation)
        draws: list[tuple[torch.Tensor, torch.Tensor]] = []
        fold = None
        with torch.inference_mode():
            for k, layer in enumerate(mlp.layers):  # the draws of BayesMLP.forward(mode="batch"), in its order
                w, b = layer.sample(n, gen)
                draws.append((w if fold is None else w * fold, b))
                if k < len(mlp.layers) - 1 and mlp.dropout is not None:
                    fold = mlp.dropout.factors((n, w.shape[2], 1), gen, w)

        def np32(t: torch.Tensor) -> np.ndarray:
            return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)

        w0, b0 = draws[0]
        w0 = w0.expand(n, *w0.shape[1:])
        self._first = (np32(w0.permute(1, 0, 2).reshape(w0.shape[1], -1)), np32(b0.expand(n, 1, b0.shape[2])))
        self._rest = [(np32(w), np32(b)) for w, b in draws[1:]]
        self._samples = n
        self._dpc = None
        if net.dpc is not None:
            d = net.dpc
            linear = lambda m: (np32(m.weight.T), np32(m.bias))  # noqa: E731  nn.Linear: x W^T + b
            self._dpc = (np32(d.dx_scale), linear(d.mlp_d[0]), linear(d.mlp_d[2]), linear(d.mlp_g[0]), linear(d.mlp_g[2]),
                         linear(d.film), d.widths)

    def _film(self, x: np.ndarray, x_prev: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """:meth:`DPC.forward` of one row: (gamma, beta) (1, width) per hidden layer."""
        if self._dpc is None:
            return None
        dx_scale, (wd1, bd1), (wd2, bd2), (wg1, bg1), (wg2, bg2), (wf, bf), widths = self._dpc
        d = self._act(np.concatenate([(x - x_prev) / dx_scale, x], axis=-1) @ wd1 + bd1) @ wd2 + bd2
        g = _sigmoid(self._act(x @ wg1 + bg1) @ wg2 + bg2)
        gb = (g * d) @ wf + bf
        n, out, start = sum(widths), [], 0
        for w in widths:
            out.append((1.0 + gb[:, start:start + w], gb[:, n + start:n + start + w]))
            start += w
        return out

    def __call__(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int = 1, generator: torch.Generator | None = None,
                 mode: str = "batch") -> torch.Tensor:
        """(S, 1, n_out): the first-chunk draws of ``predict`` applied to the row ``x`` (1, d) with its x_{t-1}."""
        xn = x.numpy()
        film = self._film(xn, x_prev.numpy())
        w0, b0 = self._first
        z = (xn @ w0).reshape(self._samples, 1, -1)
        z += b0
        for k, (w, b) in enumerate(self._rest):
            z = self._act(z)
            if film is not None:
                gamma, beta = film[k]
                z *= gamma
                z += beta
            z = np.matmul(z, w)
            z += b
        return torch.from_numpy(z)


class OnlineDBPnet:
    """``update(row) -> (mean, std)`` for one new sample at a time, arrays of shape (4,) in N.

    ``row`` is a mapping with the input columns (a dict or a pandas Series; ``run_id`` optional) or
    an array in ``spec.columns`` order (one unnamed run). Each run's last inputs are kept as its
    x_{t-1}; a run's first row uses x_{t-1} = x_t, as in the batch pipeline, so runs may
    interleave. ``reset(run_id)`` forgets one run, ``reset()`` all. The S weight sets and NS-Dropout
    factors are the ones ``predict`` draws for its first chunk of rows (:class:`DrawnNetwork`), drawn
    once: every row gets the numbers ``predict`` gives it when it lies in the first
    ``PREDICT_CHUNK_ROWS`` rows, and the same predictive distribution otherwise (``predict`` draws
    anew per chunk). The estimator's own ``_draws`` and ``_std`` post-process the draws, so a
    subclass's output head (dbpnet-cal's moment points) serves unchanged. ``std`` is None for ``bayesian=False``.
    """

    def __init__(self, estimator: DBPnet, spec: InputSpec) -> None:
        self._columns = spec.columns
        self._run_key = spec.run_key
        self._reader = RowReader(estimator.name, spec.columns)
        self._x_mean = estimator.x_scaler_.mean.astype(np.float32)  # Standardizer.transform on float32 input
        self._x_scale = estimator.x_scaler_.scale.astype(np.float32)
        self._y_mean = estimator.y_scaler_.mean
        self._y_scale = estimator.y_scaler_.scale
        estimator.net_.eval()
        served = copy.copy(estimator)  # shallow: the estimator's own _draws/_std over the drawn network, nothing copied
        served.net_ = DrawnNetwork(estimator.net_, estimator._predict_samples(), estimator.config.seed + 1)
        self._est = served
        self._samples = estimator._predict_samples()
        self._prev: dict[object, torch.Tensor] = {}

    def reset(self, run_id: object = None) -> None:
        """Forget x_{t-1} of one run (it ended) or, with None, of every run."""
        if run_id is None:
            self._prev.clear()
        else:
            self._prev.pop(run_id, None)

    def update(self, row: Mapping[str, float] | Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        if hasattr(row, "keys"):  # a mapping or a pandas Series
            run = row.get(self._run_key)
            values = self._reader.read(row)  # checked finite with the time, before x_{t-1} is replaced
        else:
            check_finite(self._est.name, row, self._columns)
            run, values = None, np.asarray(row, dtype=np.float32)
        z = (values - self._x_mean) / self._x_scale
        x = torch.from_numpy(z).view(1, -1)  # the drawn network serves on the CPU
        x_prev = self._prev.get(run, x)
        est = self._est
        with torch.inference_mode():
            out = est._draws(x, x_prev, self._samples, None, "batch")
            mean = out.mean(dim=0)[0].double().cpu().numpy() * self._y_scale + self._y_mean
            std = est._std(out)
        self._prev[run] = x
        return mean, None if std is None else std[0].double().cpu().numpy() * self._y_scale

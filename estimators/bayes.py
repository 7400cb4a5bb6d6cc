"""Mean-field Gaussian layers, NS-Dropout and the MLP the physics-informed networks are built from.

* :class:`BayesLinear`: every weight and bias an independent Gaussian ``N(mu, sigma^2)`` with
  ``sigma = ln(1 + exp(rho))`` (the paper's mean-field posterior, eq. ``mean_field_gaussian``), a
  ``N(0, prior_std^2)`` prior, reparameterised samples ``theta = mu + sigma * eps`` and the closed-form
  ``KL(Q || P)`` summed over all weights (:func:`gaussian_kl`). ``sample(n)`` draws n whole weight
  sets at once, so n forward passes are one batched matmul over the sample axis (Algorithm 1:
  one theta^(k) per mini-batch shared by its rows).
* :class:`PointLinear`: the same interface with point weights (one "sample"), for the
  deterministic networks and the "w/o Bayesian" ablation.
* :class:`NSDropout`: the paper's normal-sigmoid dropout, ``H = sigmoid(eps) / 2 + 1 / 2`` with
  ``eps ~ N(0, sigma_n^2)``, so every multiplicative factor lies in (1/2, 1).
* :class:`BayesMLP`: hidden layers ``h <- (gamma * Act(W h + b) + beta) * H`` (Algorithm 1, line
  15) with optional FiLM parameters (gamma, beta) per hidden layer and optional NS-Dropout,
  then a linear output layer. Tensors are laid out (samples, rows, features). ``forward`` draws
  the S samples one of three ways (training, batched prediction, single rows), all giving every
  row the same predictive distribution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh, "silu": F.silu}
INPLACE_ACTIVATIONS = {"relu": torch.relu_, "tanh": torch.tanh_, "silu": lambda t: F.silu(t, inplace=True)}
MODES = ("train", "batch", "local")


def gaussian_kl(mu: torch.Tensor, sigma: torch.Tensor, prior_std: float) -> torch.Tensor:
    """sum_i KL(N(mu_i, sigma_i^2) || N(0, prior_std^2)) = sum log(p/s) + (s^2 + mu^2) / (2 p^2) - 1/2."""
    p2 = prior_std * prior_std
    return (math.log(prior_std) - torch.log(sigma) + (sigma * sigma + mu * mu) / (2.0 * p2) - 0.5).sum()


class BayesLinear(nn.Module):
    """Linear layer with mean-field Gaussian weights; ``sample(n)`` gives (n, in, out) weights and (n, 1, out) biases."""

    def __init__(self, n_in: int, n_out: int, prior_std: float = 1.0, rho0: float = -5.0) -> None:
        super().__init__()
        self.prior_std = prior_std
        bound = 1.0 / math.sqrt(n_in)  # nn.Linear's default (Kaiming-uniform, a = sqrt(5)) range
        self.weight_mu = nn.Parameter(torch.empty(n_in, n_out).uniform_(-bound, bound))
        self.bias_mu = nn.Parameter(torch.empty(n_out).uniform_(-bound, bound))
        self.weight_rho = nn.Parameter(torch.full((n_in, n_out), float(rho0)))
        self.bias_rho = nn.Parameter(torch.full((n_out,), float(rho0)))

    def sigmas(self) -> tuple[torch.Tensor, torch.Tensor]:
        return F.softplus(self.weight_rho), F.softplus(self.bias_rho)

    def sample(self, n: int, generator: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
        ws, bs = self.sigmas()
        eps_w = torch.randn((n, *ws.shape), generator=generator, device=ws.device, dtype=ws.dtype)
        eps_b = torch.randn((n, 1, bs.shape[0]), generator=generator, device=bs.device, dtype=bs.dtype)
        return torch.addcmul(self.weight_mu, ws, eps_w), torch.addcmul(self.bias_mu, bs, eps_b)

    def local(self, h: torch.Tensor, n: int, generator: torch.Generator | None) -> torch.Tensor:
        """(n, B, out) pre-activations by local reparameterisation: z ~ N(h mu + mu_b, h^2 sigma^2 + sigma_b^2).

        Exact in distribution for each row (each row gets its own weight draw), at the cost of
        n x out normal draws per row instead of n whole weight sets: the way to go for one row.
        """
        ws, bs = self.sigmas()
        mean = torch.matmul(h, self.weight_mu) + self.bias_mu
        std = (torch.matmul(h * h, ws * ws) + bs * bs).sqrt_()
        eps = torch.randn((n, h.shape[-2], std.shape[-1]), generator=generator, device=std.device, dtype=std.dtype)
        return torch.addcmul(mean, std, eps)

    def kl(self) -> torch.Tensor:
        ws, bs = self.sigmas()
        return gaussian_kl(self.weight_mu, ws, self.prior_std) + gaussian_kl(self.bias_mu, bs, self.prior_std)


class PointLinear(nn.Module):
    """Linear layer with point weights, behind the :class:`BayesLinear` interface (always one sample)."""

    def __init__(self, n_in: int, n_out: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)
        self.weight = nn.Parameter(torch.empty(n_in, n_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_out).uniform_(-bound, bound))

    def sample(self, n: int, generator: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
        return self.weight.unsqueeze(0), self.bias.view(1, 1, -1)

    def local(self, h: torch.Tensor, n: int, generator: torch.Generator | None) -> torch.Tensor:
        return (torch.matmul(h, self.weight) + self.bias).expand(n, *h.shape[-2:-1], self.bias.shape[0])

    def kl(self) -> torch.Tensor:
        return self.weight.new_zeros(())


class NSDropout(nn.Module):
    """Normal-sigmoid dropout: multiply by H = sigmoid(eps) / 2 + 1 / 2, eps ~ N(0, sigma_n^2)."""

    def __init__(self, sigma_n: float) -> None:
        super().__init__()
        if sigma_n <= 0.0:
            raise ValueError(f"NS-Dropout sigma_n must be > 0, got {sigma_n}")
        self.sigma_n = float(sigma_n)

    def factors(self, shape: tuple[int, ...], generator: torch.Generator | None, like: torch.Tensor) -> torch.Tensor:
        """Fresh factors H of ``shape``, each in (1/2, 1)."""
        eps = torch.empty(shape, device=like.device, dtype=like.dtype).normal_(0.0, self.sigma_n, generator=generator)
        return eps.sigmoid_().mul_(0.5).add_(0.5)

    def forward(self, h: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return h * self.factors(tuple(h.shape), generator, h)


class BayesMLP(nn.Module):
    """MLP of Bayesian or point layers with optional FiLM modulation and NS-Dropout per hidden layer."""

    def __init__(self, n_in: int, hidden: tuple[int, ...], n_out: int, *, bayesian: bool, activation: str = "relu",
                 prior_std: float = 1.0, rho0: float = -5.0, ns_sigma: float | None = None) -> None:
        super().__init__()
        if not hidden:
            raise ValueError("BayesMLP needs at least one hidden layer")
        if activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation '{activation}'; valid: {', '.join(ACTIVATIONS)}")
        self.bayesian = bayesian
        self.activation = activation
        self.act = ACTIVATIONS[activation]
        widths = (n_in, *hidden, n_out)
        make = (lambda i, o: BayesLinear(i, o, prior_std, rho0)) if bayesian else PointLinear
        self.layers = nn.ModuleList(make(i, o) for i, o in zip(widths[:-1], widths[1:], strict=True))
        self.dropout = NSDropout(ns_sigma) if ns_sigma is not None else None

    @property
    def stochastic(self) -> bool:
        return self.bayesian or self.dropout is not None

    def kl(self) -> torch.Tensor:
        """KL(Q || P) summed over every weight and bias (0 for point weights)."""
        return sum((layer.kl() for layer in self.layers), self.layers[0].kl().new_zeros(()))

    def forward(self, x: torch.Tensor, n_samples: int = 1, generator: torch.Generator | None = None,
                film: Sequence[tuple[torch.Tensor, torch.Tensor]] | None = None, mode: str = "train") -> torch.Tensor:
        """(S, B, n_out) outputs of S weight samples for inputs x (B, n_in).

        ``film``: one (gamma, beta) pair of shape (B, width_l) per hidden layer l. ``mode`` says how
        the S draws of (theta, H) are made; every mode gives each row the same predictive
        distribution (its S outputs are independent draws of the same model), they differ only in
        cost and in whether different rows of one call share draws:

        * ``"train"``: S whole weight sets shared by the rows (Algorithm 1: one theta^(k) per
          mini-batch), one NS-Dropout factor per row and unit; autograd-friendly.
        * ``"batch"`` (prediction): the same weight sets; the NS-Dropout factors drawn once per
          sample and layer, shared by the rows like the weights, and folded into the next layer's
          weights, ``(h * H_s) W_s = h (diag(H_s) W_s)``, which saves a pass over the activations;
          activations updated in place. For one row it draws the same numbers as ``"train"``.
        * ``"local"`` (single rows): local reparameterisation (:meth:`BayesLinear.local`), S x width
          normal draws per layer instead of S whole weight sets; per-row NS-Dropout factors.
        """
        if mode not in MODES:
            raise ValueError(f"unknown mode '{mode}'; valid: {', '.join(MODES)}")
        n = n_samples if self.stochastic else 1
        inplace = not torch.is_grad_enabled()
        last = len(self.layers) - 1
        h, fold = x, None
        for k, layer in enumerate(self.layers):
            if mode == "local":
                z = layer.local(h, n, generator)
            else:
                w, b = layer.sample(n, generator)
                z = _affine(h, w if fold is None else w * fold, b)
            if k == last:
                return z
            z = INPLACE_ACTIVATIONS[self.activation](z) if inplace else self.act(z)
            if film is not None:
                gamma, beta = film[k]
                z = z.mul_(gamma).add_(beta) if inplace else torch.addcmul(beta, gamma, z)
            if self.dropout is not None:
                if mode == "batch":
                    fold = self.dropout.factors((n, z.shape[2], 1), generator, z)
                else:
                    z = z.expand(n, *z.shape[1:])
                    z = z * self.dropout.factors(tuple(z.shape), generator, z)
            h = z
        raise AssertionError("unreachable: the output layer returns")

    def draw(self, n_samples: int, generator: torch.Generator | None) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The (weights, bias) of every layer that ``forward`` (mode "train" or "batch") draws from ``generator``,
        in its order, to serve many single rows with the same S networks (:meth:`forward_drawn`)."""
        if self.dropout is not None:
            raise ValueError("BayesMLP.draw: NS-Dropout draws per row; serve it with forward(mode='local')")
        n = n_samples if self.stochastic else 1
        return [layer.sample(n, generator) for layer in self.layers]

    def forward_drawn(self, x: torch.Tensor, draws: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
        """(S, B, n_out): ``forward`` without FiLM with the weight sets of :meth:`draw` (no new draws)."""
        inplace = not torch.is_grad_enabled()
        h, last = x, len(draws) - 1
        for k, (w, b) in enumerate(draws):
            z = _affine(h, w, b)
            if k == last:
                return z
            h = INPLACE_ACTIVATIONS[self.activation](z) if inplace else self.act(z)
        raise ValueError("BayesMLP.forward_drawn: no layers drawn")


def _affine(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """b + h @ w batched over the sample axis: h (S or 1, B, i) or (B, i), w (S or 1, i, o), b (S or 1, 1, o)."""
    if h.dim() == 2:
        h = h.unsqueeze(0)
    s = max(h.shape[0], w.shape[0])
    h, w = h.expand(s, *h.shape[1:]), w.expand(s, *w.shape[1:])
    if torch.is_grad_enabled():
        return torch.baddbmm(b, h, w)
    return torch.bmm(h, w).add_(b)  # without autograd: faster than baddbmm's copy of b into the output

"""NINK and LINK: neural Koopman models (paper section II-B).

Four feed-forward networks on scaled values (states onto [-1, 1] by the training box,
pressures divided by their training maximum):

* state encoder  Phi_x^e: x_s -> z (N = 30; 2 hidden layers of 128, tanh)
* state decoder  Phi_x^d: z -> x_s (2 hidden layers of 128)
* input encoder  Phi_u^e: (x_s, u_s) -> u_tilde (NINK only; 2 hidden layers of 32)
* input decoder  Phi_u^d: (x_s, u_tilde) -> u_s (NINK only; 2 hidden layers of 32)

and ``z[k+1] = A z[k] + B u_tilde[k]``. The input networks carry a skip connection
(u_tilde = u_s + f(x_s, u_s), u_s = u_tilde + g(x_s, u_tilde)): they are still networks of
(x, u), but NINK starts training from LINK and the decoder starts near the inverse.
For LINK, u_tilde is the pressure in kPa, and B is mapped from the scaled input exactly.

torch does the training; every call outside training runs on numpy copies of the weights
(about 7 us per single-vector lift against about 30 us in eager torch, field notes).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812

from controllers.models.base import (
    BoxScaler,
    LiftedLinearModel,
    as_features,
    model_manifest,
    provenance_of,
)
from hardware.errors import ConfigError

log = logging.getLogger(__name__)

NEURAL_KINDS = ("nink", "link")
DEFAULT_N_LIFT = 30
DEFAULT_STATE_HIDDEN = (128, 128)
DEFAULT_INPUT_HIDDEN = (32, 32)


class MLP(nn.Sequential):
    """Linear layers with tanh between them (none after the last).

    A Sequential of Linear and Tanh modules (the parameter names and the numpy export see
    those), whose forward calls ``F.linear`` and ``torch.tanh`` itself: the very operations
    the modules would run, without a module call each. NINK's rollout calls two networks a
    step, and the per-module calls were a tenth of a training update (profiled).
    """

    def __init__(self, *layers: nn.Module) -> None:
        super().__init__(*layers)
        # A tuple, not a module attribute: the layers stay registered once, as children.
        self._linears = tuple(m for m in layers if isinstance(m, nn.Linear))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        *hidden, last = self._linears
        for layer in hidden:
            h = torch.tanh(F.linear(h, layer.weight, layer.bias))
        return F.linear(h, last.weight, last.bias)


def mlp(sizes: Sequence[int]) -> MLP:
    """Linear layers with tanh between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.Tanh())
    return MLP(*layers)


class KoopmanNet(nn.Module):
    """The trainable parts: the networks, A and B, all on scaled values."""

    def __init__(
        self,
        n_state: int,
        n_input: int,
        *,
        nonlinear_input: bool,
        n_lift: int = DEFAULT_N_LIFT,
        state_hidden: Sequence[int] = DEFAULT_STATE_HIDDEN,
        input_hidden: Sequence[int] = DEFAULT_INPUT_HIDDEN,
        input_state_dims: int | None = None,
    ) -> None:
        """`input_state_dims`: how many leading state coordinates the input networks see
        (all by default; a delay-embedded state lets them see the current pose only)."""
        super().__init__()
        self.nonlinear_input = nonlinear_input
        k = n_state if input_state_dims is None else int(input_state_dims)
        if not 1 <= k <= n_state:
            raise ConfigError(f"input_state_dims must lie in 1..{n_state}, got {k}")
        self.input_state_dims = k
        self.sizes = {"n_state": n_state, "n_input": n_input, "n_lift": n_lift,
                      "state_hidden": list(state_hidden), "input_hidden": list(input_hidden),
                      "input_state_dims": k}
        self.state_encoder = mlp([n_state, *state_hidden, n_lift])
        self.state_decoder = mlp([n_lift, *state_hidden, n_state])
        self.A = nn.Parameter(torch.empty(n_lift, n_lift))
        self.B = nn.Parameter(torch.empty(n_lift, n_input))
        if nonlinear_input:
            self.input_encoder = mlp([k + n_input, *input_hidden, n_input])
            self.input_decoder = mlp([k + n_input, *input_hidden, n_input])

    @torch.no_grad()
    def reset_parameters(self, generator: torch.Generator) -> None:
        """Seeded init (no global RNG): PyTorch's default uniform bounds, A near 0.9 I."""
        for module in self.modules():
            if isinstance(module, nn.Linear):
                bound = 1.0 / np.sqrt(module.in_features)
                module.weight.uniform_(-bound, bound, generator=generator)
                module.bias.uniform_(-bound, bound, generator=generator)
        N = self.A.shape[0]
        self.A.copy_(0.9 * torch.eye(N, dtype=self.A.dtype))
        self.A.add_(torch.empty_like(self.A).uniform_(-0.01, 0.01, generator=generator))
        self.B.uniform_(-0.1, 0.1, generator=generator)

    def encode_input(self, xs: torch.Tensor, us: torch.Tensor) -> torch.Tensor:
        if not self.nonlinear_input:
            return us
        xs = xs[..., :self.input_state_dims]
        return us + self.input_encoder(torch.cat([xs, us], dim=-1))

    def decode_input(self, xs: torch.Tensor, u_tilde: torch.Tensor) -> torch.Tensor:
        if not self.nonlinear_input:
            return u_tilde
        xs = xs[..., :self.input_state_dims]
        return u_tilde + self.input_decoder(torch.cat([xs, u_tilde], dim=-1))

    def rollout(self, z0: torch.Tensor, u_tilde: torch.Tensor) -> torch.Tensor:
        """z0 (B, N), u_tilde (B, R, m) -> lifted trajectory (B, R+1, N), z0 first."""
        zs = [z0]
        A_T, B_T = self.A.T, self.B.T
        forced = u_tilde @ B_T  # all B u_tilde terms at once
        for k in range(u_tilde.shape[1]):
            zs.append(zs[-1] @ A_T + forced[:, k])
        return torch.stack(zs, dim=1)


def _to_numpy(t: torch.Tensor) -> np.ndarray:
    """A float64 numpy copy of `t` from whatever device it is on."""
    return t.detach().cpu().double().numpy().copy()


def _numpy_layers(seq: nn.Sequential) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(_to_numpy(m.weight).T.copy(), _to_numpy(m.bias))
            for m in seq if isinstance(m, nn.Linear)]


def _run_layers(layers: list[tuple[np.ndarray, np.ndarray]], h: np.ndarray) -> np.ndarray:
    for W, b in layers[:-1]:
        h = np.tanh(h @ W + b)
    W, b = layers[-1]
    return h @ W + b


class NeuralKoopman(LiftedLinearModel):
    """Common body of NINK and LINK; build one with :func:`build_neural_model`."""

    kind: ClassVar[str]
    input_is_linear: ClassVar[bool]

    def __init__(
        self,
        net: KoopmanNet,
        state_scaler: BoxScaler,
        input_scaler: BoxScaler,
        state_columns: Sequence[str],
        input_columns: Sequence[str],
        tilde_bounds: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        if net.nonlinear_input == self.input_is_linear:
            raise ConfigError(f"a {self.kind} model needs nonlinear_input="
                              f"{not self.input_is_linear} in its network")
        if self.input_is_linear and np.any(input_scaler.center != 0):
            raise ConfigError("LINK keeps u_tilde in kPa, so its input scaler must not shift "
                              "(use BoxScaler.scale_only)")
        self.net = net
        self.state_scaler = state_scaler
        self.input_scaler = input_scaler
        self.state_columns_ = tuple(state_columns)
        self.input_columns_ = tuple(input_columns)
        self.tilde_bounds = tilde_bounds
        self.provenance: dict[str, Any] = {}
        self.sync_from_net()

    def sync_from_net(self) -> None:
        """Copy the network's weights to the numpy arrays every non-training call uses."""
        self._enc = _numpy_layers(self.net.state_encoder)
        self._dec = _numpy_layers(self.net.state_decoder)
        self._A = _to_numpy(self.net.A)
        B_scaled = _to_numpy(self.net.B)
        if self.input_is_linear:
            self._B = B_scaled / self.input_scaler.half  # u_tilde in kPa
        else:
            self._B = B_scaled
            self._uenc = _numpy_layers(self.net.input_encoder)
            self._udec = _numpy_layers(self.net.input_decoder)

    # ------------------------------------------------------------------ dims and matrices
    @property
    def n_state(self) -> int:
        return self.net.sizes["n_state"]

    @property
    def n_input(self) -> int:
        return self.net.sizes["n_input"]

    @property
    def n_lift(self) -> int:
        return self.net.sizes["n_lift"]

    @property
    def A(self) -> np.ndarray:  # noqa: N802
        return self._A

    @property
    def B(self) -> np.ndarray:  # noqa: N802
        return self._B

    # ------------------------------------------------------------------ maps (numpy)
    def lift(self, x: np.ndarray) -> np.ndarray:
        xs = self.state_scaler.transform(as_features(x, self.n_state, "x"))
        return _run_layers(self._enc, xs)

    def decode_state(self, z: np.ndarray) -> np.ndarray:
        return self.state_scaler.inverse(_run_layers(self._dec, as_features(z, self.n_lift, "z")))

    def encode_input(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        u = as_features(u, self.n_input, "u")
        if self.input_is_linear:
            return u
        xs = self._input_state(x)
        xu = _pair(xs, self.input_scaler.transform(u))
        return xu[..., xs.shape[-1]:] + _run_layers(self._uenc, xu)

    def decode_input(self, x: np.ndarray, u_tilde: np.ndarray) -> np.ndarray:
        u_tilde = as_features(u_tilde, self.n_input, "u_tilde")
        if self.input_is_linear:
            return u_tilde
        xs = self._input_state(x)
        xu = _pair(xs, u_tilde)
        return self.input_scaler.inverse(xu[..., xs.shape[-1]:] + _run_layers(self._udec, xu))

    def _input_state(self, x: np.ndarray) -> np.ndarray:
        """The scaled state coordinates the input networks see."""
        xs = self.state_scaler.transform(as_features(x, self.n_state, "x"))
        return xs[..., :self.net.input_state_dims]

    @property
    def input_tilde_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.tilde_bounds is None:
            raise ConfigError("input_tilde_bounds are set by training; this model has none")
        low, high = self.tilde_bounds
        return np.array(low, dtype=float), np.array(high, dtype=float)

    # ------------------------------------------------------------------ description
    @property
    def manifest(self) -> dict[str, Any]:
        lifting = {
            "activation": "tanh",
            "input_skip_connection": not self.input_is_linear,
            "dtype": str(self.net.A.dtype).removeprefix("torch."),
            **self.net.sizes,
        }
        return model_manifest(self, lifting)

    def state_dict_for_artifact(self) -> dict[str, torch.Tensor]:
        """The network's state_dict (on the CPU) plus scalers and u_tilde bounds, all plain
        tensors."""
        arrays = {**self.state_scaler.to_arrays("state"), **self.input_scaler.to_arrays("input")}
        low, high = self.input_tilde_bounds
        arrays.update(tilde_low=low, tilde_high=high)
        out = {f"net.{k}": v.detach().cpu() for k, v in self.net.state_dict().items()}
        out.update({f"aux.{k}": torch.as_tensor(np.asarray(v, dtype=float))
                    for k, v in arrays.items()})
        return out

    @classmethod
    def from_state_dict(cls, manifest: dict[str, Any],
                        state: dict[str, torch.Tensor]) -> NeuralKoopman:
        """Rebuild from a manifest and :meth:`state_dict_for_artifact` (shapes must match)."""
        lifting = manifest["lifting"]
        dtype = getattr(torch, lifting.get("dtype", "float32"))
        net = KoopmanNet(
            int(lifting["n_state"]), int(lifting["n_input"]),
            nonlinear_input=not cls.input_is_linear, n_lift=int(lifting["n_lift"]),
            state_hidden=lifting["state_hidden"], input_hidden=lifting["input_hidden"],
            input_state_dims=lifting.get("input_state_dims"),
        ).to(dtype)
        net.load_state_dict({k[4:]: v for k, v in state.items() if k.startswith("net.")})
        aux = {k[4:]: v.double().numpy() for k, v in state.items() if k.startswith("aux.")}
        model = cls(net, BoxScaler.from_arrays(aux, "state"), BoxScaler.from_arrays(aux, "input"),
                    manifest["state_columns"], manifest["input_columns"],
                    (aux["tilde_low"], aux["tilde_high"]))
        model.provenance = provenance_of(manifest)
        return model


def _pair(xs: np.ndarray, us: np.ndarray) -> np.ndarray:
    """Concatenate scaled state and input, broadcasting one over the other's batch."""
    if xs.shape[:-1] != us.shape[:-1]:
        batch = np.broadcast_shapes(xs.shape[:-1], us.shape[:-1])
        xs = np.broadcast_to(xs, batch + xs.shape[-1:])
        us = np.broadcast_to(us, batch + us.shape[-1:])
    return np.concatenate([xs, us], axis=-1)


class NonlinearInputKoopman(NeuralKoopman):
    """NINK: u_tilde = Phi_u^e(x, u)."""

    kind: ClassVar[str] = "nink"
    input_is_linear: ClassVar[bool] = False


class LinearInputKoopman(NeuralKoopman):
    """LINK: u_tilde = u."""

    kind: ClassVar[str] = "link"
    input_is_linear: ClassVar[bool] = True


NEURAL_CLASSES: dict[str, type[NeuralKoopman]] = {
    "nink": NonlinearInputKoopman,
    "link": LinearInputKoopman,
}


def build_neural_model(
    kind: str,
    state_scaler: BoxScaler,
    input_scaler: BoxScaler,
    state_columns: Sequence[str],
    input_columns: Sequence[str],
    *,
    generator: torch.Generator,
    dtype: torch.dtype = torch.float32,
    n_lift: int = DEFAULT_N_LIFT,
    state_hidden: Sequence[int] = DEFAULT_STATE_HIDDEN,
    input_hidden: Sequence[int] = DEFAULT_INPUT_HIDDEN,
    input_state_dims: int | None = None,
) -> NeuralKoopman:
    """A freshly initialised NINK or LINK (seeded through `generator`)."""
    if kind not in NEURAL_CLASSES:
        raise ConfigError(f"neural model kind must be one of {NEURAL_KINDS}, got {kind!r}")
    cls = NEURAL_CLASSES[kind]
    net = KoopmanNet(len(state_columns), len(input_columns),
                     nonlinear_input=not cls.input_is_linear, n_lift=n_lift,
                     state_hidden=state_hidden, input_hidden=input_hidden,
                     input_state_dims=input_state_dims).to(dtype)
    net.reset_parameters(generator)
    return cls(net, state_scaler, input_scaler, state_columns, input_columns)

"""The vectorised R-step loss (paper eq. 10-12) on batches of trial windows.

A window is R+1 scaled states x_0..x_R and R scaled inputs u_0..u_{R-1} of one trial.
x_0 is encoded once and rolled out in the lifted space with the recorded inputs; it is
never re-encoded. The targets gamma_k = Phi_x^e(x_k) and the recorded pairs' input
encodings are computed once per distinct sample of the batch (overlapping windows share
most of their samples) and gathered, so the only step-by-step loop is the rollout.

Two rollouts (``input_state``): ``recorded`` feeds the input encoder the recorded x_k
(the paper's eq. 10 as written); ``predicted`` feeds it the decoded predicted state
Phi_x^d(z_k), which is how ``predict`` and the MPC use the model (eq. 13). The two are the
same for LINK, whose input encoder ignores the state.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from controllers.models.neural import KoopmanNet
from controllers.training.config import InputState


@dataclass(frozen=True)
class LossTerms:
    """Mean squared errors (scaled units) averaged over windows, steps and coordinates."""

    lifted: torch.Tensor
    state: torch.Tensor
    inverse: torch.Tensor

    def weighted(self, lifted_w: float, state_w: float, input_w: float) -> torch.Tensor:
        return lifted_w * self.lifted + state_w * self.state + input_w * self.inverse


@dataclass(frozen=True)
class WindowBatch:
    """Windows X (B, R+1, n), U (B, R, m) plus their distinct samples.

    ``samples_x`` (S, n) and ``samples_u`` (S, m) hold each distinct sample once;
    ``position`` (B, R+1) says where window b's step k sits among them.
    """

    X: torch.Tensor
    U: torch.Tensor
    samples_x: torch.Tensor
    samples_u: torch.Tensor
    position: torch.Tensor

    def to(self, device: torch.device) -> WindowBatch:
        """The same batch on `device` (batches are built on the CPU)."""
        return WindowBatch(*(t.to(device) for t in (self.X, self.U, self.samples_x,
                                                   self.samples_u, self.position)))

    def per_step(self, values: torch.Tensor, inputs: bool = False) -> torch.Tensor:
        """Per-sample values (S, d) -> per window step (B, R+1, d), or (B, R, d) for inputs."""
        pos = self.position[:, :-1] if inputs else self.position
        return values[pos]


def r_step_terms(net: KoopmanNet, batch: WindowBatch, input_state: InputState = "recorded",
                 with_inverse: bool = True) -> LossTerms:
    """The three loss terms of one batch of windows.

    lifted: ||gamma_k - z_k||^2 for k = 1..R with z_0 = gamma_0 and
    z_{k+1} = A z_k + B u_tilde_k; state: ||x_k - Phi_x^d(z_k)||^2 for k = 0..R;
    inverse (NINK): ||u_k - Phi_u^d(x_k, Phi_u^e(x_k, u_k))||^2 on the recorded pairs, or
    zero without ``with_inverse`` (a phase that gives it no weight: at the paper's batch of
    8 computing it anyway took 15 % of an update).
    """
    gamma = batch.per_step(net.state_encoder(batch.samples_x))
    recorded_tilde = net.encode_input(batch.samples_x, batch.samples_u)
    if input_state == "predicted" and net.nonlinear_input:
        z, x_hat = predicted_input_rollout(net, gamma[:, 0], batch.U)
    else:
        z = recorded_rollout(net, batch, gamma, recorded_tilde)
        x_hat = net.state_decoder(z)
    return LossTerms(torch.mean((z[:, 1:] - gamma[:, 1:]) ** 2),
                     torch.mean((x_hat - batch.X) ** 2),
                     inversion_error(net, batch, recorded_tilde) if with_inverse
                     else torch.zeros((), dtype=batch.X.dtype, device=batch.X.device))


def recorded_rollout(net: KoopmanNet, batch: WindowBatch, gamma: torch.Tensor | None = None,
                     recorded_tilde: torch.Tensor | None = None) -> torch.Tensor:
    """z (B, R+1, N) from gamma_0 with the recorded pairs' u_tilde (eq. 10 as written)."""
    if gamma is None:
        gamma = batch.per_step(net.state_encoder(batch.samples_x))
    if recorded_tilde is None:
        recorded_tilde = net.encode_input(batch.samples_x, batch.samples_u)
    return net.rollout(gamma[:, 0], batch.per_step(recorded_tilde, inputs=True))


def predicted_input_rollout(net: KoopmanNet, z0: torch.Tensor,
                            U: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """z (B, R+1, N) and x_hat (B, R+1, n) with u_tilde_k = Phi_u^e(Phi_x^d(z_k), u_k)."""
    zs, xs = [z0], [net.state_decoder(z0)]
    A_T, B_T = net.A.T, net.B.T
    for k in range(U.shape[1]):
        zs.append(zs[-1] @ A_T + net.encode_input(xs[-1], U[:, k]) @ B_T)
        xs.append(net.state_decoder(zs[-1]))
    return torch.stack(zs, dim=1), torch.stack(xs, dim=1)


def inversion_error(net: KoopmanNet, batch: WindowBatch,
                    recorded_tilde: torch.Tensor) -> torch.Tensor:
    """NINK's input-decoder term over the windows' recorded pairs; zero for LINK."""
    if not net.nonlinear_input:
        return torch.zeros((), dtype=batch.X.dtype, device=batch.X.device)
    u_back = net.decode_input(batch.samples_x, recorded_tilde)
    return torch.mean(batch.per_step((u_back - batch.samples_u) ** 2, inputs=True))


def decoder_terms(net: KoopmanNet, batch: WindowBatch, z: torch.Tensor) -> LossTerms:
    """The decoder-only phase: the decoders on a rollout z (B, R+1, N) of the frozen lifting
    (the input encoder is frozen too, so its outputs carry no gradient)."""
    with torch.no_grad():
        recorded_tilde = net.encode_input(batch.samples_x, batch.samples_u)
    return LossTerms(torch.zeros((), dtype=batch.X.dtype, device=batch.X.device),
                     torch.mean((net.state_decoder(z) - batch.X) ** 2),
                     inversion_error(net, batch, recorded_tilde))

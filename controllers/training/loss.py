"""The vectorised R-step loss (paper eq. 10-12) on batches of trial windows.

A window is R+1 scaled states x_0..x_R and R scaled inputs u_0..u_{R-1} of one trial.
x_0 is encoded once and rolled out in the lifted space with the recorded inputs; it is
never re-encoded. Every state of the window goes through the encoder in one call (the
targets gamma_k = Phi_x^e(x_k)), the input encoder sees the recorded (x_k, u_k) in one call,
and only the N-dimensional linear recursion runs step by step.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from controllers.models.neural import KoopmanNet


@dataclass(frozen=True)
class LossTerms:
    """Mean squared errors (scaled units) averaged over windows, steps and coordinates."""

    lifted: torch.Tensor
    state: torch.Tensor
    inverse: torch.Tensor

    def weighted(self, lifted_w: float, state_w: float, input_w: float) -> torch.Tensor:
        return lifted_w * self.lifted + state_w * self.state + input_w * self.inverse


def r_step_terms(net: KoopmanNet, X: torch.Tensor, U: torch.Tensor) -> LossTerms:
    """X (B, R+1, n) scaled states, U (B, R, m) scaled inputs -> the three loss terms.

    lifted: ||gamma_k - z_k||^2 for k = 1..R with z_0 = gamma_0 and
    z_{k+1} = A z_k + B u_tilde_k; state: ||x_k - Phi_x^d(z_k)||^2 for k = 0..R;
    inverse (NINK): ||u_k - Phi_u^d(x_k, Phi_u^e(x_k, u_k))||^2.
    """
    gamma = net.state_encoder(X)
    u_tilde = net.encode_input(X[:, :-1], U)
    z = net.rollout(gamma[:, 0], u_tilde)
    lifted = torch.mean((z[:, 1:] - gamma[:, 1:]) ** 2)
    decoded = decoder_terms(net, X, U, z, u_tilde)
    return LossTerms(lifted, decoded.state, decoded.inverse)


def decoder_terms(net: KoopmanNet, X: torch.Tensor, U: torch.Tensor, z: torch.Tensor,
                  u_tilde: torch.Tensor) -> LossTerms:
    """Phase 2 of the paper schedule: the decoders on precomputed z (B, R+1, N), u_tilde."""
    state = torch.mean((net.state_decoder(z) - X) ** 2)
    if net.nonlinear_input:
        inverse = torch.mean((net.decode_input(X[:, :-1], u_tilde) - U) ** 2)
    else:
        inverse = torch.zeros((), dtype=X.dtype)
    return LossTerms(torch.zeros((), dtype=X.dtype), state, inverse)

"""Training loop of NINK and LINK: R-step loss, paper or joint schedule, early stopping.

Deterministic on the CPU: the initial weights and the batch order come from one seeded
``torch.Generator``. Adam runs fused (one kernel for all parameters) when this torch build
supports it on the CPU, else with the ``foreach`` implementation.

A phase runs in rounds: an epoch (one pass over the shuffled windows) each, or, with a
budget in updates (``max_updates``), ``validations`` equal shares of that budget, so that
its cost does not grow with the dataset. The validation trial is scored after each round.

Device-clean: the weights are initialised on the CPU (the same weights for a seed on every
device), the batches are built on the CPU (``torch.unique`` and the seeded shuffles) and
then moved to the training device, and the trained network comes back to the CPU.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from itertools import islice
from typing import NamedTuple

import numpy as np
import torch

from controllers.evaluation.regimes import window_rows
from controllers.models.base import BoxScaler
from controllers.models.neural import NeuralKoopman, build_neural_model
from controllers.training.config import TrainConfig
from controllers.training.loss import (
    LossTerms,
    WindowBatch,
    decoder_terms,
    r_step_terms,
    recorded_rollout,
)
from hardware.dataset import Dataset
from hardware.errors import TrainingDivergedError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainProgress:
    """Reported after every round (an epoch, or a share of an update budget): phase
    ``encode``/``joint``/``decode``, the round and how many the phase has at most, the
    optimiser updates so far in the phase, losses (scaled units)."""

    phase: str
    epoch: int
    max_epochs: int
    train_loss: float
    val_loss: float | None
    updates: int = 0


ProgressCallback = Callable[[TrainProgress], None]


def make_adam(params: list[torch.nn.Parameter], lr: float,
              weight_decay: float) -> torch.optim.Adam:
    """Fused Adam where the CPU build has it, else foreach (both beat the default loop)."""
    try:
        return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError) as e:
        log.info("fused Adam unavailable (%s); using foreach", e)
        return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, foreach=True)


def torch_generator(seed: int) -> torch.Generator:
    """A torch.Generator seeded from np.random.SeedSequence(seed)."""
    state = np.random.SeedSequence(seed).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


class _Windows:
    """Scaled R-step windows of one dataset, drawn as batches that share their samples."""

    def __init__(self, dataset: Dataset, horizon: int, state_scaler: BoxScaler,
                 input_scaler: BoxScaler, dtype: torch.dtype) -> None:
        states, inputs, rows = window_rows(dataset, horizon)
        self.samples_x = torch.as_tensor(state_scaler.transform(states), dtype=dtype)
        self.samples_u = torch.as_tensor(input_scaler.transform(inputs), dtype=dtype)
        self.rows = torch.as_tensor(rows)

    def __len__(self) -> int:
        return len(self.rows)

    def batch(self, idx: torch.Tensor | None = None,
              device: torch.device | None = None) -> WindowBatch:
        """The windows `idx` (all when None), each distinct sample listed once; built on the
        CPU (``torch.unique`` runs there) and moved to `device`."""
        rows = self.rows if idx is None else self.rows[idx]
        distinct, position = torch.unique(rows, return_inverse=True)
        batch = WindowBatch(self.samples_x[rows], self.samples_u[rows[:, :-1]],
                            self.samples_x[distinct], self.samples_u[distinct], position)
        return batch if device is None else batch.to(device)


def epoch_rounds(n_windows: int, batch_size: int, epochs: int,
                 generator: torch.Generator) -> Iterator[list[torch.Tensor]]:
    """One round per epoch: a fresh shuffle cut into batches (the last one may be short)."""
    for _ in range(epochs):
        order = torch.randperm(n_windows, generator=generator)
        yield list(order.split(batch_size))


def budget_rounds(n_windows: int, batch_size: int, max_updates: int, rounds: int,
                  generator: torch.Generator) -> Iterator[list[torch.Tensor]]:
    """`max_updates` full batches in `rounds` near-equal rounds, whatever `n_windows` is.

    The batches run through consecutive shuffles of the windows; one may span two of them.
    A batch never holds more windows than there are (a smaller dataset gives full-data
    batches).
    """
    size = min(batch_size, n_windows)
    rounds = min(rounds, max_updates)
    batches = _full_batches(n_windows, size, generator)
    done = 0
    for r in range(1, rounds + 1):
        end = max_updates * r // rounds
        yield list(islice(batches, end - done))
        done = end


def _full_batches(n_windows: int, size: int,
                  generator: torch.Generator) -> Iterator[torch.Tensor]:
    carry = torch.empty(0, dtype=torch.long)
    while True:
        order = torch.cat([carry, torch.randperm(n_windows, generator=generator)])
        full = len(order) // size * size
        yield from order[:full].split(size)
        carry = order[full:]


@dataclass
class _Stopper:
    """Tracks the best validation loss and a copy of the weights that reached it."""

    patience: int | None
    best: float = float("inf")
    best_epoch: int = -1
    best_state: dict[str, torch.Tensor] | None = None
    waited: int = 0

    def update(self, net: torch.nn.Module, epoch: int, val: float) -> bool:
        """Record the epoch; True when training should stop."""
        if val < self.best:
            self.best, self.best_epoch, self.waited = val, epoch, 0
            self.best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
            return False
        self.waited += 1
        return self.patience is not None and self.waited >= self.patience


class _WeightAverage:
    """Exponential moving average of parameters (Polyak averaging), zero-debiased.

    Large steps leave the raw weights noisy at the end of training; validating and keeping
    the average instead gave a smooth validation curve and a lower held-out error (measured,
    docs/models.md). As in Adam, the share of the initial weights (decay^t after t updates)
    is removed, so a short run averages its iterates rather than its starting point.
    """

    def __init__(self, params: list[torch.nn.Parameter], decay: float) -> None:
        self.params, self.decay, self.updates = params, decay, 0
        self.initial = [p.detach().clone() for p in params]
        self.average = [p.detach().clone() for p in params]

    def update(self) -> None:
        self.updates += 1
        with torch.no_grad():  # one call for all: each tensor gets lerp_'s arithmetic
            torch._foreach_lerp_(self.average, self.params, 1.0 - self.decay)

    def apply(self) -> None:
        """Replace the weights by their (debiased) average for good."""
        if not self.updates:
            return
        initial_share = self.decay ** self.updates
        with torch.no_grad():
            for avg, init, p in zip(self.average, self.initial, self.params, strict=True):
                p.copy_((avg - initial_share * init) / (1.0 - initial_share))

    @contextmanager
    def applied(self) -> Iterator[None]:
        """The averaged weights in place for the duration of the block."""
        live = [p.detach().clone() for p in self.params]
        self.apply()
        try:
            yield
        finally:
            with torch.no_grad():
                for saved, p in zip(live, self.params, strict=True):
                    p.copy_(saved)


class NeuralFit(NamedTuple):
    """What :func:`train_neural` returns."""

    model: NeuralKoopman
    history: list[dict[str, float | str | None]]
    best_epoch: int
    updates: int
    """optimiser updates run, over every phase (early stopping included)"""


def train_neural(
    kind: str,
    train: Dataset,
    val: Dataset | None,
    config: TrainConfig,
    seed: int,
    progress: ProgressCallback | None = None,
    device: torch.device | str = "cpu",
    input_state_dims: int | None = None,
) -> NeuralFit:
    """Train NINK or LINK on `device`; the returned model's network is on the CPU.

    With ``patience`` set and a validation set, training stops after ``patience`` rounds
    without improvement and keeps the weights of the best validation round; otherwise it
    runs every round and keeps the last weights (the paper's protocol). With ``ema_decay``
    the weights validated, copied at the best round and kept are the averaged ones (the
    history's train loss stays that of the raw weights). ``input_state_dims`` limits what
    NINK's input networks see to the leading state coordinates (a delay embedding's x_k).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    try:
        return _train(kind, train, val, config, seed, progress, torch.device(device),
                      input_state_dims)
    finally:
        torch.set_num_threads(threads)


def _train(
    kind: str,
    train: Dataset,
    val: Dataset | None,
    config: TrainConfig,
    seed: int,
    progress: ProgressCallback | None,
    device: torch.device,
    input_state_dims: int | None,
) -> NeuralFit:
    dtype = torch.float64 if config.dtype == "float64" else torch.float32
    generator = torch_generator(seed)
    state_scaler = BoxScaler.fit(train.states)
    # LINK keeps u_tilde = u in kPa, so its input is scaled without a shift.
    input_scaler = (BoxScaler.fit(train.inputs) if kind == "nink"
                    else BoxScaler.scale_only(train.inputs))
    model = build_neural_model(kind, state_scaler, input_scaler, train.state_columns,
                               train.input_columns, generator=generator, dtype=dtype,
                               input_state_dims=input_state_dims)
    net = model.net.to(device)
    data = _Windows(train, config.horizon, state_scaler, input_scaler, dtype)
    val_batch = (_validation_batch(_Windows(val, config.horizon, state_scaler, input_scaler,
                                            dtype), config.validation_windows, device)
                 if val is not None else None)
    history: list[dict[str, float | str | None]] = []
    updates_run = 0

    def run_phase(phase: str, params: list[torch.nn.Parameter], budget: tuple[int, int | None],
                  train_terms: Callable[[torch.Tensor], LossTerms],
                  val_terms: Callable[[], LossTerms], input_w: float) -> int:
        """Train `params` for `budget` = (epochs, or with max_updates rounds, max_updates)."""
        nonlocal updates_run
        n_rounds, max_updates = budget
        weights = (config.lifted_weight, config.state_weight, input_w)
        optimizer = make_adam(params, config.lr, config.weight_decay)
        # The cosine decay runs over the epochs, or over the updates of a budget.
        scheduler = (torch.optim.lr_scheduler.CosineAnnealingLR(
            optimizer, T_max=max_updates or n_rounds) if config.lr_schedule == "cosine"
            else None)
        stopper = _Stopper(config.patience)
        average = _WeightAverage(params, config.ema_decay) if config.ema_decay else None
        rounds = (epoch_rounds(len(data), config.batch_size, n_rounds, generator)
                  if max_updates is None else
                  budget_rounds(len(data), config.batch_size, max_updates, n_rounds, generator))
        updates = 0
        for epoch, batches in enumerate(rounds):
            # The loss is summed on the device: no host synchronisation per update.
            total = torch.zeros((), dtype=torch.float64, device=device)
            count = 0
            for idx in batches:
                loss = train_terms(idx).weighted(*weights)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                if average is not None:
                    average.update()
                if scheduler is not None and max_updates is not None:
                    scheduler.step()
                total += loss.detach().double() * len(idx)
                count += len(idx)
            updates += len(batches)
            if scheduler is not None and max_updates is None:
                scheduler.step()
            train_loss = float(total) / count
            # Validation and the best-round copy use the averaged weights when there are any.
            swap = average is not None and val_batch is not None
            with average.applied() if swap else nullcontext():
                v = None
                if val_batch is not None:
                    with torch.no_grad():
                        terms = val_terms()
                    # What matters downstream: decoded states, and pressures from u_tilde.
                    v = float(terms.state + input_w * terms.inverse)
                _check_finite(f"{kind} training, {phase} phase, {_round_name(max_updates)} "
                              f"{epoch + 1} of {n_rounds}", train_loss, v, params, config.lr)
                stop = v is not None and stopper.update(net, epoch, v)
            history.append({"phase": phase, "epoch": epoch, "updates": updates,
                            "train_loss": train_loss, "val_loss": v,
                            "lr": optimizer.param_groups[0]["lr"]})
            if progress is not None:
                progress(TrainProgress(phase, epoch, n_rounds, train_loss, v, updates))
            if stop:
                log.info("%s %s phase stopped early at round %d (best %d)", kind, phase,
                         epoch, stopper.best_epoch)
                break
        updates_run += updates
        if config.patience is not None and stopper.best_state is not None:
            net.load_state_dict(stopper.best_state)
            return stopper.best_epoch
        if average is not None:
            average.apply()
        return epoch

    def r_step(input_w: float) -> tuple[Callable[[torch.Tensor], LossTerms],
                                        Callable[[], LossTerms], float]:
        """The training and validation terms of a phase that weighs the inverse by input_w,
        and that weight (run_phase's last three arguments)."""
        with_inverse = input_w > 0
        return (lambda idx: r_step_terms(net, data.batch(idx, device), config.input_state,
                                         with_inverse),
                lambda: r_step_terms(net, val_batch, config.input_state, with_inverse), input_w)

    first_budget = ((config.max_epochs, None) if config.max_updates is None
                    else (min(config.validations, config.max_updates), config.max_updates))
    if config.schedule == "joint":
        best_epoch = run_phase("joint", list(net.parameters()), first_budget,
                               *r_step(config.input_weight))
    else:
        # The input decoder is phase 2's: its inversion term waits for it, if there is one.
        waits = config.decoder_epochs > 0
        first = [p for name, p in net.named_parameters()
                 if not (waits and name.startswith("input_decoder"))]
        best_epoch = run_phase("encode", first, first_budget,
                               *r_step(0.0 if waits else config.input_weight))
    if config.decoder_epochs:
        # Decoders only, on the frozen lifting: the rolled-out z are computed once.
        decoders = [p for name, p in net.named_parameters()
                    if name.startswith(("state_decoder", "input_decoder"))]
        for p in net.parameters():
            p.requires_grad_(False)
        for p in decoders:
            p.requires_grad_(True)
        with torch.no_grad():
            z_train = recorded_rollout(net, data.batch(device=device))
            z_val = recorded_rollout(net, val_batch) if val_batch is not None else None

        def decode(idx: torch.Tensor) -> LossTerms:
            return decoder_terms(net, data.batch(idx, device), z_train[idx.to(device)])

        def decode_val() -> LossTerms:
            return decoder_terms(net, val_batch, z_val)

        run_phase("decode", decoders, (config.decoder_epochs, None), decode, decode_val,
                  config.input_weight)
        for p in net.parameters():
            p.requires_grad_(True)
    net.to("cpu")
    model.sync_from_net()
    model.tilde_bounds = _tilde_box(model, train)
    return NeuralFit(model, history, best_epoch, updates_run)


def _validation_batch(windows: _Windows, at_most: int | None,
                      device: torch.device) -> WindowBatch:
    """All the validation windows, or `at_most` of them evenly spaced."""
    if at_most is None or at_most >= len(windows):
        return windows.batch(device=device)
    return windows.batch(torch.linspace(0, len(windows) - 1, at_most).round().long(), device)


def _round_name(max_updates: int | None) -> str:
    return "epoch" if max_updates is None else f"validation round (budget {max_updates} updates)"


def _check_finite(where: str, train_loss: float, val_loss: float | None,
                  params: list[torch.nn.Parameter], lr: float) -> None:
    """TrainingDivergedError unless the epoch's training loss, the validation loss after its
    last update and the weights are finite: a NaN surfacing later, in the evaluation, would
    not say where it began."""
    weights_finite = all(bool(torch.isfinite(p).all()) for p in params)
    if np.isfinite(train_loss) and np.isfinite(val_loss or 0.0) and weights_finite:
        return
    raise TrainingDivergedError(
        f"{where} diverged: the training loss is {train_loss}, the validation loss "
        f"{val_loss}, and the weights are {'' if weights_finite else 'not '}finite; lower the "
        f"learning rate (now {lr:g})")


def _tilde_box(model: NeuralKoopman, train: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """The box of u_tilde over the training data: the encoder's image for NINK."""
    u_tilde = model.encode_input(train.states, train.inputs)
    return u_tilde.min(axis=0), u_tilde.max(axis=0)

"""Training configurations and the two presets (``paper`` and ``fast``)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware.errors import ConfigError

InputState = Literal["recorded", "predicted"]
"""Which state NINK's input encoder sees in the R-step rollout (controllers.training.loss)."""

DEFAULT_HORIZON = 20
"""R of the R-step loss; at least the MPC horizon (20 steps, 10 s at 2 Hz)."""


class TrainConfig(BaseModel):
    """How a model is trained (the EDMD/SSM fits use only ridge, delays and, for MBKM, the
    monomial degree; PCC, a static model, none of them).

    schedule ``paper``: phase 1 trains the encoders, A, B and the state decoder on the
    lifted + decoded R-step loss, phase 2 freezes all of that and trains the decoders
    (state decoder on the rolled-out lifted states, input decoder as the encoder's inverse)
    for ``decoder_epochs``. The decoder is part of phase 1 because the lifted loss alone is
    minimised by a constant encoder; without a decoder phase (``decoder_epochs`` 0) phase 1
    trains the input decoder too. ``joint`` trains everything on the sum of the losses,
    then runs the same decoder-only phase when ``decoder_epochs`` > 0.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    batch_size: int = Field(8, ge=1)
    lr: float = Field(1e-3, gt=0.0)
    max_epochs: int = Field(200, ge=1, description="passes over the training windows of the "
                            "first phase; unused when max_updates is set")
    max_updates: int | None = Field(
        None, ge=1, description="the first phase's budget in optimiser updates, whatever the "
        "dataset size: every batch is full (a batch may span two shuffles of the windows), "
        "the cosine decay runs over the updates and the validation trial is scored "
        "`validations` times, evenly spaced; None: max_epochs passes over the data")
    validations: int = Field(60, ge=1, description="with max_updates: how often the "
                             "validation trial is scored over the budget (patience counts "
                             "these scorings)")
    validation_windows: int | None = Field(
        None, ge=1, description="score at most this many of the validation trials' R-step "
        "windows, evenly spaced (neighbours overlap in all but one sample), so that a "
        "scoring costs the same on any dataset; None scores them all")
    decoder_epochs: int = Field(0, ge=0, description="decoder-only phase on the frozen lifting")
    horizon: int = Field(DEFAULT_HORIZON, ge=1, description="R of the R-step loss")
    schedule: Literal["paper", "joint"] = "paper"
    lr_schedule: Literal["constant", "cosine"] = "constant"
    patience: int | None = Field(None, ge=1, description="early stopping on the validation "
                                 "trial after this many epochs (or validations, with "
                                 "max_updates) without improvement; None trains to the end")
    input_state: InputState = Field(
        "recorded", description="the state NINK's input encoder sees in the R-step rollout: "
        "the recorded x_k (eq. 10 as written) or the decoded prediction, as predict() and "
        "the MPC use it (eq. 13)")
    ema_decay: float | None = Field(None, gt=0.0, lt=1.0, description="validate and keep an "
                                    "exponential moving average of the weights")
    weight_decay: float = Field(0.0, ge=0.0)
    lifted_weight: float = Field(1.0, ge=0.0)
    state_weight: float = Field(1.0, ge=0.0)
    input_weight: float = Field(1.0, ge=0.0, description="input-decoder inversion (NINK)")
    dtype: Literal["float32", "float64"] = "float32"
    ridge: float = Field(0.0, ge=0.0, description="ridge of the EDMD / SSM least squares")
    delays: int = Field(0, ge=0, le=10, description="delay coordinates: the lifted models "
                        "see x and u of the last `delays` samples too (controllers/models/"
                        "delay.py); 0, as in the paper, gives none")
    monomial_degree: int = Field(4, ge=1, le=6, description="MBKM's total monomial degree "
                                 "(4 gives the paper's N = 35 on the pose)")
    torch_threads: int = Field(1, ge=1, description="intra-op threads while training: these "
                               "nets are too small to gain, and on a loaded 2-core machine 2 "
                               "threads ran 7x slower than 1 (measured)")

    @model_validator(mode="after")
    def _decoder_phase_needs_recorded_inputs(self) -> TrainConfig:
        # The decoder-only phase trains on a rollout computed once; with predicted input
        # states that rollout depends on the very decoder being trained.
        if self.decoder_epochs and self.input_state == "predicted":
            raise ValueError("decoder_epochs > 0 needs input_state='recorded': with "
                             "predicted input states the rollout depends on the decoder")
        return self


PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(batch_size=8, lr=1e-3, max_epochs=200, decoder_epochs=50,
                         schedule="paper"),
    # A budget in updates, so the cost does not grow with the data: 1,200 updates of 128
    # windows, sized for the first start's ten models to fit its 60 s on 2 cores (an
    # estimate from CPU times, not yet measured quietly), beat the epoch preset on the
    # default dataset and miss it on a 45,000-sample arm (docs/models.md "Training at
    # scale"). max_epochs=60 gives the earlier, epoch-based fast preset (720 updates on the
    # default dataset, 11,000 to 18,000 on 45,000 samples).
    "fast": TrainConfig(batch_size=128, lr=1e-2, max_epochs=60, max_updates=1200,
                        validations=60, validation_windows=512, schedule="joint",
                        lr_schedule="cosine", patience=15, ema_decay=0.98, lifted_weight=0.3,
                        input_state="predicted", delays=2, monomial_degree=2),
}
"""``fast`` carries delay coordinates (2 samples of x and u) and, for MBKM, degree 2 since
they measured best open loop (docs/results.md); ``paper`` is the paper's protocol, without
them. The fast schedule without delays is ``fast`` with ``delays=0, monomial_degree=4``."""


def resolve_config(preset: str | TrainConfig, **overrides: object) -> TrainConfig:
    """A preset by name (or a config) with field overrides applied.

    Overriding ``max_epochs`` without ``max_updates`` asks for an epoch budget: it clears
    the preset's update budget (``fast`` with ``max_epochs=60`` is the epoch-based preset).
    """
    if isinstance(preset, TrainConfig):
        base = preset
    elif preset in PRESETS:
        base = PRESETS[preset]
    else:
        raise ConfigError(f"unknown training preset {preset!r}; choose one of {list(PRESETS)}")
    if "max_epochs" in overrides and "max_updates" not in overrides:
        overrides = {**overrides, "max_updates": None}
    return TrainConfig(**{**base.model_dump(), **overrides}) if overrides else base

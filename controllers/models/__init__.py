"""Models of the catheter: lifted linear (Koopman) models and the PCC kinematic model."""

from controllers.models.base import LiftedLinearModel

__all__ = ["LiftedLinearModel"]

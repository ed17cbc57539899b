"""Models of the catheter: lifted linear (Koopman) models and the PCC kinematic model.

NINK and LINK (controllers.models.neural) need torch and are imported from there.
"""

from controllers.models.artifact import load_model, read_manifest, save_model
from controllers.models.base import LiftedLinearModel
from controllers.models.linear import LinearStateSpace
from controllers.models.monomial import MonomialKoopman
from controllers.models.pcc import PCCModel

__all__ = [
    "LiftedLinearModel",
    "LinearStateSpace",
    "MonomialKoopman",
    "PCCModel",
    "load_model",
    "read_manifest",
    "save_model",
]

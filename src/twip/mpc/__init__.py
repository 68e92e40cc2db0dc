"""The Dynamic Model Decomposition MPC of Section III: config, QP formulations, controller."""

from twip.mpc.condensed import CondensedQP
from twip.mpc.config import MPCConfig
from twip.mpc.controller import DMDMPC, MPCStep
from twip.mpc.sparse import SparseQP

__all__ = ["DMDMPC", "CondensedQP", "MPCConfig", "MPCStep", "SparseQP"]

"""The learner layer: CRM, HRM, cross-product baselines and reward shaping over SB3.

Imports torch and stable-baselines3; nothing below this layer does.
"""

from rmdsl.learners.config import TrainConfig, make_config
from rmdsl.learners.crm_buffer import CounterfactualMachine, CRMReplayBuffer
from rmdsl.learners.crm_ppo import CRMPPO
from rmdsl.learners.hrm import HRM
from rmdsl.learners.train import TrainResult, evaluate, train

__all__ = ["CRMPPO", "CRMReplayBuffer", "HRM", "CounterfactualMachine", "TrainConfig", "TrainResult", "evaluate", "make_config", "train"]

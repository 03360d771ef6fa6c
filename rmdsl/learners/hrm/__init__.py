"""Hierarchical RL for reward machines (HRM): one option per machine edge.

HRM (Toro Icarte et al., "Reward Machines: Exploiting Reward Function
Structure in Reinforcement Learning", 2022) turns every edge ``u1 -> u2`` of
the reward machine that changes the state into an *option*: a low-level policy
whose goal is to make the machine take that edge. A high-level *controller*
picks, in the current machine state ``u``, one of the options leaving ``u``;
the option acts until the machine state changes or the episode ends, and the
controller picks again.

Option policies
    All options share ONE stable-baselines3 off-policy model over the
    observation ``env_obs ⊕ one_hot(option)``, acting in the env's own action
    space: for Box actions DDPG (the default), SAC, TD3 or TQC, for Discrete
    ones DQN (``config.algo``; the registry's ``hrm_option`` learners). Every real step is relevant to every option, so the
    replay buffer (:class:`OptionReplayBuffer`) stores each real transition
    once and expands it at sample time to ``(transition, option)`` pairs, the
    pattern of the CRM buffer. The reward of option ``(u1, u2)`` for a step
    with labels ``L`` is the original code's::

        un = δ(u1, L)
        done = env_terminated or un != u1
        r = machine reward of (u1, L)          # plus shaping, if configured
            + r_max   if u1 != u2 == un        # the option reached its target
            + r_min   elif done                # it ended any other way

    ``r_max`` is by default the task's largest reward (:func:`reward_scale`:
    1000 on the study's tasks, as the original code's ``--r_max``; 1 on the
    MiniGrid office), ``r_min`` 0.

    As in the original, option ``(u1, u2)`` is only used for a step when
    ``u1`` is reachable given the previous step of the same episode: ``u1 ∈
    valid_states = {δ(u, L_prev) : u the source of some option}`` (every
    state is valid at an episode's first step). Sampling is uniform over the
    valid pairs, the same distribution as the original's buffer that holds
    each relevant experience explicitly. Time-limit truncation is never done.

Controller
    A small DQN written here in torch: a Q-network over the wrapped
    observation (``env_obs ⊕ one_hot(machine state)``) with one output per
    option, a target network, Adam, ε-greedy acting and a replay of
    option-level (SMDP) transitions ``(s, o, R, s', done, k)`` with ``R =
    Σ_{i<k} γ^i r_i`` (the rewards the env returns, so shaped when shaping is
    on) and the target ``R + γ^k (1 - done) max_{o' valid in s'} Q'(s', o')``.
    Options not leaving the current machine state are masked out both when
    acting and in the target's max.

Dead ends
    Every non-terminal state of a minimal machine has an edge that changes the
    state, unless it is a *dead end* (a non-terminal sink, e.g. after a safety
    violation). Without self-loop options such a state would have no option to
    run, so HRM adds the self-loop ``(u, u)`` of every dead end as an extra
    option (:func:`hrm_options`). Its reward is the machine reward of the step
    (never ``r_max``), i.e. it learns to do the best the machine still allows.
    :func:`option_edges` (the count behind the default batch size) does not
    include these extras; none of the eight benchmark machines has a dead end.

Differences from the original code (deliberate)
    * An option also ends when the episode ends: the original kept the
      running option (and its start state) across a time-limit reset. A
      truncated option's SMDP transition bootstraps (``done = False``).
    * Option policies explore as their learner does, where the original
      always used DDPG with adaptive parameter noise on continuous actions
      (and tabular Q-learning or DQN on its grid worlds): DQN acts
      ε-greedily with its own annealed ε (``exploration_fraction``) and
      copies its target network every ``target_update_interval`` steps, as
      in SB3's loop; SAC and TQC sample their own stochastic policies; DDPG and TD3 add Gaussian action noise
      (``config.action_noise``) to the greedy action, and act greedily when
      it is 0; only DDPG as baselines ran it with ``param_noise`` > 0 keeps
      the original's scheme (a perturbed copy of the actor, redrawn every
      episode), without action noise on top. Options train every
      ``train_freq`` steps with ``gradient_steps`` updates (SB3's scheme)
      instead of 50 updates every 100 steps.
    * The controller's Q-target is the plain (not double) DQN target with a
      hard target-network copy; its TD loss is the Huber loss with gradient
      norm clipping at 10, as in the original.

Modules
    :mod:`~rmdsl.learners.hrm.options` (the options, their rewards and the
    option replay buffer), :mod:`~rmdsl.learners.hrm.controller` (the SMDP
    controller), :mod:`~rmdsl.learners.hrm.learner` (the :class:`HRM` façade
    with an SB3-like API: ``learn``, ``predict``, ``save``, ``load``).
"""

from rmdsl.learners.hrm.controller import Controller, SMDPReplay
from rmdsl.learners.hrm.learner import FORMAT_VERSION, HRM
from rmdsl.learners.hrm.options import (
    OptionMachine,
    OptionReplayBuffer,
    default_option_batch,
    hrm_options,
    option_edges,
    reward_scale,
)

__all__ = [
    "FORMAT_VERSION",
    "HRM",
    "Controller",
    "OptionMachine",
    "OptionReplayBuffer",
    "SMDPReplay",
    "default_option_batch",
    "hrm_options",
    "option_edges",
    "reward_scale",
]

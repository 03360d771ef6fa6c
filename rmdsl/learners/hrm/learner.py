"""The HRM learner: the controller picks options, the options act, both learn.

:class:`HRM` has an SB3-like API (``learn``, ``predict``, ``save``, ``load``,
``save_replay_buffer``, ``load_replay_buffer``) so that training, checkpoints,
resume and evaluation treat it like an SB3 model. The semantics, and where
they deliberately differ from the original code, are in the docstring of
:mod:`rmdsl.learners.hrm`.

Size: about 580 lines, one class on purpose: the SB3-like surface (learn,
predict, save, load, buffers) of a learner that drives two models; the
options and the controller are their own modules.
"""

from __future__ import annotations

import io
import json
import pathlib
import zipfile
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.utils import configure_logger, get_device, set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv

from rmdsl.errors import RmdslError
from rmdsl.learners.hrm.controller import Controller
from rmdsl.learners.hrm.options import OptionMachine, OptionReplayBuffer, default_option_batch, hrm_options, reward_scale
from rmdsl.runs.algorithms import ALGORITHMS, listing

__all__ = ["FORMAT_VERSION", "HRM"]

FORMAT_VERSION = 1


class _OptionSpaceEnv(gym.Env):
    """A never-stepped env that only carries the option observation and action spaces.

    SB3 models take their spaces from an env; this is how the option model
    gets ``env_obs ⊕ one_hot(option)`` through the public constructor (which
    then runs ``_setup_model`` and builds the :class:`OptionReplayBuffer`)
    without touching SB3 internals. HRM steps the real env itself.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, observation_space: spaces.Box, action_space: spaces.Space) -> None:
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed=None, options=None):  # pragma: no cover - never called
        raise RuntimeError("the option-space env is never stepped; HRM drives the real env")

    def step(self, action):  # pragma: no cover - never called
        raise RuntimeError("the option-space env is never stepped; HRM drives the real env")


class HRM:
    """HRM with SB3 option policies and a torch DQN controller, with an SB3-like API.

    The option policies act in the env's own action space: Box with DDPG,
    SAC, TD3 or TQC, Discrete with DQN (the learners the registry marks
    ``hrm_option``, each in its ``action_spaces``).

    Like SB3's algorithms it takes its hyperparameters as arguments;
    :func:`rmdsl.learners.methods.hrm_arguments` derives them from a
    training configuration.

    Args:
        env: The training env: a flat-observation :class:`RewardMachineEnv`,
            possibly wrapped (``Monitor``, ``ShapedRewardEnv``); single, not
            vectorised.
        task: The compiled task (its machine defines the options).
        option_algo: The option learner's name in the registry
            (:data:`rmdsl.runs.algorithms.ALGORITHMS`; one with
            ``hrm_option``: ddpg, sac, td3 or tqc for Box actions, dqn for
            Discrete ones), recorded in saves.
        option_class: The class that learns the options (default: the
            registry's SB3 class of ``option_algo``; e.g.
            :class:`~rmdsl.learners.baselines_ddpg.BaselinesDDPG`).
        option_kwargs: Further constructor settings of the option learner
            (learning rate, buffer size, ``tau``, ``learning_starts``,
            ``policy_kwargs``, ...); HRM sets its replay buffer, batch size,
            gamma, seed, device, ``train_freq`` and ``gradient_steps``.
        batch_size: Batch size of the option updates (default: the study's
            100 per option, :func:`~rmdsl.learners.hrm.options.default_option_batch`).
        gamma: The discount of options and controller.
        seed: The seed of both learners.
        device: The torch device.
        train_freq: Steps between option updates.
        gradient_steps: Option updates each ``train_freq`` steps (< 0: as many as ``train_freq``).
        action_noise: The option policies' exploration noise (DDPG, TD3), or
            ``None`` (SAC and TQC explore with their stochastic policies,
            DQN ε-greedily with its own annealed ε).
        self_loops: Also make options of self-loops.
        r_min: The option reward of a step that leaves the option's edge.
        r_max: The option reward of a step that takes it; ``None``: the task's largest reward (:func:`~rmdsl.learners.hrm.options.reward_scale`).
        controller_lr: The controller's learning rate.
        controller_batch_size: SMDP transitions per controller update.
        controller_exploration: The controller's ε.
        controller_net_arch: The controller's hidden layers.
        controller_buffer_size: SMDP transitions kept (original: 50 000).
        controller_learning_starts: SMDP transitions before the controller's
            first update (the original's default 1000, its Half-Cheetah setting 100).
        controller_target_update_interval: SMDP transitions between target
            copies (the original's default 500, its Half-Cheetah setting 100).
        activation_fn: The controller's activation (a torch module class).
        tensorboard_log: TensorBoard folder when no logger is set.
        prune: Skip options whose source is unreachable given the previous
            step (original: always on).
        verbose: SB3 verbosity of the default logger.
        potentials: The shaping potentials, or ``None`` for none
            (:attr:`~rmdsl.learners.resolved_run.ResolvedRun.potentials`).

    Raises:
        RmdslError: Unsupported observation space or option algorithm.
    """

    def __init__(
        self,
        env: gym.Env,
        task,
        option_algo: str = "ddpg",
        option_class: type | None = None,
        option_kwargs: dict[str, Any] | None = None,
        *,
        batch_size: int | None = None,
        gamma: float = 0.99,
        seed: int | None = None,
        device: str = "auto",
        train_freq: int = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        self_loops: bool = False,
        r_min: float = 0.0,
        r_max: float | None = None,
        controller_lr: float = 1e-4,
        controller_batch_size: int = 32,
        controller_exploration: float = 0.1,
        controller_net_arch: list[int] | None = None,
        controller_buffer_size: int = 50_000,
        controller_learning_starts: int = 1000,
        controller_target_update_interval: int = 500,
        activation_fn: type[th.nn.Module] = th.nn.ReLU,
        tensorboard_log: str | None = None,
        prune: bool = True,
        verbose: int = 0,
        potentials: np.ndarray | None = None,
    ) -> None:
        algorithm = ALGORITHMS.get(option_algo)
        if algorithm is None or not algorithm.hrm_option:
            raise RmdslError(f"HRM's option policies are learned with {listing(hrm_option=True)}, not {option_algo!r}")
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise RmdslError("HRM needs flat Box observations (obs_mode='flat')")
        self.env_raw = env
        self.task = task
        self.option_algo = option_algo
        self.machine = task.machine
        self.num_states = self.machine.num_states
        self.env_dim = space.shape[0] - self.num_states
        if self.env_dim <= 0:
            raise RmdslError("observation has no room for the one-hot machine state")
        self.options = hrm_options(self.machine, self_loops)
        self.num_options = len(self.options)
        self.batch_size = int(batch_size) if batch_size is not None else default_option_batch(self.machine, self_loops)
        self.tensorboard_log = tensorboard_log
        self.verbose = verbose
        self.seed = seed
        self.gamma = float(gamma)
        self.train_freq = max(int(train_freq), 1)
        self.gradient_steps = self.train_freq if gradient_steps < 0 else int(gradient_steps)
        self.device = get_device(device)

        if seed is not None:  # as SB3's algorithms: no seed, no global reseeding
            set_random_seed(seed)
        if r_max is None:
            r_max = reward_scale(self.machine.tables)
        self.option_machine = OptionMachine(
            self.machine.tables, self.options, r_min, r_max, potentials, gamma, task.env_end,
        )
        self.option_observation_space = spaces.Box(
            low=np.concatenate([space.low[: self.env_dim], np.zeros(self.num_options, dtype=space.dtype)]),
            high=np.concatenate([space.high[: self.env_dim], np.ones(self.num_options, dtype=space.dtype)]),
            dtype=space.dtype,
        )
        self.action_space = env.action_space
        self.observation_space = space
        self._option_eye = np.eye(self.num_options, dtype=space.dtype)

        kwargs: dict[str, Any] = dict(option_kwargs or {})
        kwargs.update(
            batch_size=self.batch_size,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=OptionReplayBuffer,
            replay_buffer_kwargs={"machine": self.option_machine, "prune": prune},
            seed=seed,
            device=self.device,
            verbose=0,
        )
        self._option_space_env = _OptionSpaceEnv(self.option_observation_space, env.action_space)
        option_cls = option_class if option_class is not None else algorithm.learner_class("sb3")
        self.option_model = option_cls("MlpPolicy", self._option_space_env, **kwargs)
        self.learning_starts = int(self.option_model.learning_starts)
        self.action_noise = action_noise

        self.controller = Controller(
            obs_dim=space.shape[0],
            in_state=self.option_machine.in_state,
            net_arch=list(controller_net_arch or kwargs.get("policy_kwargs", {}).get("net_arch", [256, 256])),
            activation=activation_fn,
            lr=controller_lr,
            batch_size=controller_batch_size,
            exploration=controller_exploration,
            buffer_size=controller_buffer_size,
            learning_starts=controller_learning_starts,
            target_update_interval=controller_target_update_interval,
            device=self.device,
            seed=seed,
        )

        self.vec_env = DummyVecEnv([lambda: env])
        self.num_timesteps = 0
        self._total_timesteps = 0
        self._episode_num = 0
        self._logger: Logger | None = None
        self._custom_logger = False
        # Training-time rollout state.
        self._last_obs: np.ndarray | None = None
        self._option: int | None = None
        self._option_start_obs: np.ndarray | None = None
        self._option_return = 0.0
        self._option_steps = 0
        self._first_reset = True
        # Evaluation-time option state of predict().
        self._eval_option: int | None = None
        self._eval_state: int | None = None

    # -- SB3-like plumbing ------------------------------------------------------
    @property
    def replay_buffer(self) -> OptionReplayBuffer:
        """The option replay buffer (the option model's)."""
        return self.option_model.replay_buffer  # type: ignore[return-value]

    @property
    def logger(self) -> Logger:
        """The logger (a silent one until :meth:`set_logger` or :meth:`learn`)."""
        if self._logger is None:
            self._logger = Logger(folder=None, output_formats=[])
            self.option_model.set_logger(self._logger)
        return self._logger

    def set_logger(self, logger: Logger) -> None:
        """Uses ``logger`` for HRM's and the option model's records (also in later :meth:`learn` calls)."""
        self._logger = logger
        self._custom_logger = True
        self.option_model.set_logger(logger)

    def get_env(self) -> DummyVecEnv:
        """The training env as a one-env VecEnv (for callbacks; HRM steps the env itself)."""
        return self.vec_env

    def machine_state(self, obs: np.ndarray) -> int:
        """The machine state encoded in a wrapped observation's one-hot part."""
        return int(np.argmax(np.asarray(obs)[self.env_dim :]))

    def option_observation(self, obs: np.ndarray, option: int) -> np.ndarray:
        """``env_obs ⊕ one_hot(option)`` for a wrapped observation."""
        return np.concatenate((np.asarray(obs)[: self.env_dim], self._option_eye[option])).astype(
            self.option_observation_space.dtype, copy=False
        )

    # -- acting -------------------------------------------------------------------
    def _explore_action(self, obs: np.ndarray, option: int) -> np.ndarray:
        """The training-time action of ``option``: random before ``learning_starts``, then noisy."""
        opt_obs = self.option_observation(obs, option)
        if self.num_timesteps < self.learning_starts:
            return self.option_model.action_space.sample()
        if getattr(self.option_model, "param_noise", None) is not None:
            # One perturbation of the option policies per episode, as the original's OptionDDPG.
            scaled = self.option_model.exploration_action(opt_obs[None])[0]
            return self.option_model.policy.unscale_action(scaled).astype(self.action_space.dtype)
        if self.action_noise is None:  # SAC, TQC: their stochastic policy; DQN: ε-greedy
            action, _ = self.option_model.predict(opt_obs, deterministic=False)
            return action
        action, _ = self.option_model.predict(opt_obs, deterministic=True)
        if isinstance(self.action_space, spaces.Box):
            policy = self.option_model.policy
            scaled = np.clip(policy.scale_action(action) + self.action_noise(), -1.0, 1.0)
            action = policy.unscale_action(scaled).astype(self.action_space.dtype)
        return action

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, None]:
        """The action for a wrapped observation (evaluation; never explores the controller).

        For a single observation HRM keeps an evaluation-time option: it is
        re-chosen greedily when the machine state in ``observation`` differs
        from the state the option was chosen in (which covers every option
        termination and most episode starts), or when ``episode_start`` says
        so. An episode that starts in the state the previous one ended in
        (e.g. truncated in the initial state) keeps the running option unless
        ``episode_start`` is passed or :meth:`reset_option` is called. A batch
        of observations is answered statelessly (a greedy option per row).

        Args:
            observation: ``env_obs ⊕ one_hot(u)`` or a batch of them.
            state: Ignored (SB3 compatibility).
            episode_start: Optional flags marking episode starts.
            deterministic: Passed to the option policy (DDPG and TD3 are
                deterministic in any case; no action noise is added here).

        Returns:
            ``(action, None)``.
        """
        obs = np.asarray(observation)
        if obs.ndim == 2:
            actions = []
            for row in obs:
                option = self.controller.act(row, self.machine_state(row), explore=False)
                actions.append(self._predict_with(row, option, deterministic))
            return np.stack(actions), None
        u = self.machine_state(obs)
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset_option()
        if self._eval_option is None or u != self._eval_state:
            self._eval_option = self.controller.act(obs, u, explore=False)
            self._eval_state = u
        return self._predict_with(obs, self._eval_option, deterministic), None

    def _predict_with(self, obs: np.ndarray, option: int, deterministic: bool) -> np.ndarray:
        action, _ = self.option_model.predict(self.option_observation(obs, option), deterministic=deterministic)
        return action

    def reset_option(self) -> None:
        """Forgets the evaluation-time option (the next :meth:`predict` chooses anew)."""
        self._eval_option = None
        self._eval_state = None

    # -- learning -------------------------------------------------------------------
    def _make_callback(self, callback) -> BaseCallback | None:
        if callback is None:
            return None
        if isinstance(callback, list):
            callback = CallbackList(callback)
        if not isinstance(callback, BaseCallback):
            raise TypeError("callback must be an SB3 BaseCallback, a list of them or None")
        callback.init_callback(self)  # type: ignore[arg-type]
        return callback

    def _reset_env(self) -> None:
        seed = self.seed if self._first_reset else None
        self._first_reset = False
        obs, _ = self.env_raw.reset(seed=seed)
        self._last_obs = obs
        self._option = None
        if hasattr(self.option_model, "episode_started"):
            self.option_model.episode_started()

    def learn(
        self,
        total_timesteps: int,
        callback: BaseCallback | list[BaseCallback] | None = None,
        log_interval: int | None = None,
        tb_log_name: str = "HRM",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> HRM:
        """Runs ``total_timesteps`` env steps of HRM.

        Each step: if no option runs, the controller picks one (ε-greedy) among
        those leaving the current machine state; the option policy acts
        (uniformly random before ``learning_starts``, then with exploration
        noise); the step is stored once in the option buffer; the option ends
        when the machine state changes or the episode ends, and its SMDP
        transition trains the controller. The option model trains with SB3's
        own ``train(gradient_steps, batch_size)`` every ``train_freq`` steps
        after ``learning_starts``.

        Args:
            total_timesteps: Env steps to run (more, on top of ``num_timesteps``,
                when ``reset_num_timesteps`` is false).
            callback: SB3 callback(s), given ``locals`` ``infos`` and ``dones``
                (one-env lists) at every step.
            log_interval: Dump the logger every this many episodes (``None``: never).
            tb_log_name: TensorBoard run name of the default logger.
            reset_num_timesteps: Start counting at 0 and reset the env.
            progress_bar: Not supported (use a callback).

        Returns:
            ``self``.

        Raises:
            KeyboardInterrupt: Propagated unchanged (the caller checkpoints).
        """
        if progress_bar:
            raise ValueError("HRM.learn has no built-in progress bar; use a callback")
        if reset_num_timesteps:
            self.num_timesteps = 0
            self._episode_num = 0
        total = int(total_timesteps) + self.num_timesteps
        self._total_timesteps = total
        if not self._custom_logger:
            self._logger = configure_logger(self.verbose, self.tensorboard_log, tb_log_name, reset_num_timesteps)
            self.option_model.set_logger(self._logger)
        if reset_num_timesteps or self._last_obs is None:
            self._reset_env()
        cb = self._make_callback(callback)
        if cb is not None:
            cb.on_training_start(locals(), globals())
        train_freq, gradient_steps = self.train_freq, self.gradient_steps
        continue_training = True
        while continue_training and self.num_timesteps < total:
            if cb is not None and self.num_timesteps % train_freq == 0:
                cb.on_rollout_start()
            obs = self._last_obs
            if self._option is None:
                self._option = self.controller.act(obs, self.machine_state(obs), explore=True)
                self._option_start_obs = obs
                self._option_return = 0.0
                self._option_steps = 0
            action = self._explore_action(obs, self._option)
            new_obs, reward, terminated, truncated, info = self.env_raw.step(action)
            self.num_timesteps += 1
            done = bool(terminated or truncated)
            self.replay_buffer.add(
                obs[None], new_obs[None], np.asarray(action)[None], np.array([reward]), np.array([done]), [info]
            )
            self._option_model_stepped(total)

            self._option_return += (self.gamma**self._option_steps) * float(reward)
            self._option_steps += 1
            source = self.options[self._option][0]
            next_state = int(info["rm_next_state"])
            if done or next_state != source:
                self._end_option(new_obs, bool(terminated), next_state)

            # As SB3's DummyVecEnv reports them (callbacks read these keys).
            info["TimeLimit.truncated"] = bool(truncated and not terminated)
            if done:
                self._episode_num += 1
                info["terminal_observation"] = new_obs
            # Set before the callback runs: if it interrupts, the next learn() resets a finished episode.
            self._last_obs = None if done else new_obs
            if cb is not None:
                cb.update_locals(
                    {
                        "infos": [info],
                        "dones": np.array([done]),
                        "rewards": np.array([reward], dtype=np.float32),
                        "new_obs": new_obs[None],
                        "actions": np.asarray(action)[None],
                    }
                )
                continue_training = cb.on_step()
            if done:
                self._reset_env()
                if log_interval is not None and self._episode_num % log_interval == 0:
                    self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
                    self.logger.dump(step=self.num_timesteps)

            if self.num_timesteps % train_freq == 0:
                if cb is not None:
                    cb.on_rollout_end()
                if self.num_timesteps > self.learning_starts and gradient_steps > 0:
                    self.option_model.num_timesteps = self.num_timesteps
                    self.option_model.train(gradient_steps=gradient_steps, batch_size=self.batch_size)
        if cb is not None:
            cb.on_training_end()
        return self

    def _option_model_stepped(self, total: int) -> None:
        """Runs the option model's per-step hooks, as SB3's ``collect_rollouts`` does after each env step.

        HRM steps the env itself, so it owes the option model what SB3's loop
        would do: the progress its schedules read, and ``_on_step``, where DQN
        copies its target network every ``target_update_interval`` steps and
        anneals its ε (the continuous learners' hook does nothing).
        """
        model = self.option_model
        model.num_timesteps = self.num_timesteps
        model._update_current_progress_remaining(self.num_timesteps, total)
        model._on_step()

    def _end_option(self, new_obs: np.ndarray, terminated: bool, next_state: int) -> None:
        """Stores the running option's SMDP transition, trains the controller, clears the option."""
        self.controller.add(
            self._option_start_obs,
            self._option,
            self._option_return,
            new_obs,
            terminated,
            self.gamma**self._option_steps,
            next_state,
        )
        loss = self.controller.train_step()
        if loss is not None:
            self.logger.record("hrm/controller_loss", loss)
        self.logger.record("hrm/option_steps", self._option_steps)
        self._option = None

    # -- saving -------------------------------------------------------------------
    @staticmethod
    def _zip_path(path: str | pathlib.Path) -> pathlib.Path:
        p = pathlib.Path(path)
        return p if p.suffix else p.with_suffix(".zip")

    def save(self, path: str | pathlib.Path) -> None:
        """Saves both networks (and optimizers) and the options in one zip.

        The zip holds ``hrm.json`` (metadata), ``option_model.zip`` (the SB3
        option model's own save) and ``controller.pt`` (the controller's
        networks, optimizer and counters). Replay buffers are not included
        (see :meth:`save_replay_buffer`).
        """
        path = self._zip_path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "format": FORMAT_VERSION,
            "algo": self.option_algo,
            "options": [list(o) for o in self.options],
            "batch_size": self.batch_size,
            "num_timesteps": self.num_timesteps,
            "episodes": self._episode_num,
        }
        option_bytes = io.BytesIO()
        self.option_model.save(option_bytes)
        controller_bytes = io.BytesIO()
        th.save(self.controller.state_dict(), controller_bytes)
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("hrm.json", json.dumps(meta, indent=2))
            zf.writestr("option_model.zip", option_bytes.getvalue())
            zf.writestr("controller.pt", controller_bytes.getvalue())

    @classmethod
    def load(cls, path: str | pathlib.Path, env: gym.Env, task, **kwargs: Any) -> HRM:
        """Rebuilds an HRM learner for ``env`` and restores a :meth:`save`.

        Args:
            path: The saved zip.
            env: The env to continue on (or evaluate in).
            task: The compiled task (must give the saved options).
            **kwargs: Passed to the constructor (its ``option_algo`` must
                match the save; the batch size is the save's).

        Raises:
            RmdslError: Not an HRM save, or one of another task or algorithm.
        """
        path = cls._zip_path(path)
        try:
            with zipfile.ZipFile(path) as zf:
                meta = json.loads(zf.read("hrm.json"))
                option_bytes = zf.read("option_model.zip")
                controller_bytes = zf.read("controller.pt")
        except (KeyError, zipfile.BadZipFile) as exc:
            raise RmdslError(f"{path} is not an HRM model: {exc}") from None
        if meta.get("format") != FORMAT_VERSION:
            raise RmdslError(f"{path}: unsupported HRM save format {meta.get('format')!r}")
        asked = kwargs.get("option_algo", "ddpg")
        if meta["algo"] != asked:
            raise RmdslError(f"{path} holds {meta['algo']} option policies, the config asks for {asked}")
        model = cls(env, task, batch_size=meta["batch_size"], **kwargs)
        if [list(o) for o in model.options] != meta["options"]:
            raise RmdslError(f"{path} was trained with options {meta['options']}, this task has {model.options}")
        # SB3's own load restores everything its save wrote (weights, optimizers,
        # entropy coefficients, update counts, BaselinesDDPG's adapted noise)
        # onto the option-space env, and checks the spaces match.
        option_cls = type(model.option_model)
        model.option_model = option_cls.load(io.BytesIO(option_bytes), env=model._option_space_env, device=model.device)
        model.controller.load_state_dict(
            th.load(io.BytesIO(controller_bytes), map_location=model.device, weights_only=True)
        )
        model.num_timesteps = int(meta["num_timesteps"])
        model._episode_num = int(meta.get("episodes", 0))
        return model

    def save_replay_buffer(self, path: str | pathlib.Path) -> None:
        """Pickles the option buffer and the controller's SMDP replay together."""
        save_to_pkl(
            path, {"format": FORMAT_VERSION, "options": self.replay_buffer, "controller": self.controller.replay}
        )

    def load_replay_buffer(self, path: str | pathlib.Path) -> None:
        """Restores :meth:`save_replay_buffer`'s buffers.

        Raises:
            RmdslError: The buffers belong to other options.
        """
        data = load_from_pkl(path)
        if not isinstance(data, dict) or data.get("format") != FORMAT_VERSION:
            raise RmdslError(f"{path} is not an HRM replay buffer")
        buf = data["options"]
        if tuple(buf.machine.options) != tuple(self.options) or buf.env_dim != self.env_dim:
            raise RmdslError(f"{path} holds experience for other options")
        buf.device = self.device
        self.option_model.replay_buffer = buf
        self.controller.replay = data["controller"]

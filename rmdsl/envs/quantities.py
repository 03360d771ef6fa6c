"""A task's declared quantities bound to one environment: checked, read into ``info``, placed at a start.

The compiler says what each quantity means (:mod:`rmdsl.compiler.quantities`:
an ``info`` key, an element of the observation, MuJoCo's ``qpos``/``qvel``,
a body's or a site's position or velocity); this module reads them from a
live environment. :func:`task_quantities` finds the declaration of every
quantity a task reads on the environment it runs on (the task's own, else
the environment's shipped domain, else, on an environment without
declarations, the ``info`` key of that name). :class:`QuantityReader` checks
every source against the environment when the environment is made (a body,
site or index it lacks is a :class:`~rmdsl.errors.SourceError` at the
source, naming what it has), writes the values rmdsl computes into ``info``
after every reset and step (as :attr:`Quantity.info_key
<rmdsl.compiler.quantities.Quantity.info_key>`), so that every labelling path
reads every quantity from ``info``, fills ``info`` keys that are missing from
their fallback sources, and places the robot at a start.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping

import gymnasium as gym
import numpy as np

from rmdsl.compiler.quantities import Quantity, Source, env_quantities, implicit_quantity
from rmdsl.compiler.task_data import Task
from rmdsl.envs.point_mass import PointMassEnv
from rmdsl.errors import RmdslError, did_you_mean

__all__ = ["QuantityReader", "task_quantities"]

#: On an environment without declarations these names fall back on MuJoCo's (and the point mass's)
#: generalised coordinates where ``info`` lacks them, as rmdsl always did; ``y`` only where the first joint
#: is free (qpos then starts with x, y).
_IMPLICIT_STATE = {"x": ("qpos", 0), "y": ("qpos", 1), "x_velocity": ("qvel", 0), "y_velocity": ("qvel", 1)}


def task_quantities(task: Task, env_id: str, start: bool = True) -> dict[str, Quantity]:
    """The declaration of every quantity ``task`` reads, on the environment ``env_id``.

    The task's own declarations travel with it; the rest come from
    ``env_id``'s shipped domain (which need not be the task's environment:
    ``rmdsl/Point1D-Task1-v0`` runs a cheetah task on the point mass). On an
    environment without a domain, a name the task does not declare is the
    ``info`` key of that name. ``start``: include the quantities the task's
    start distribution places.

    Raises:
        RmdslError: ``env_id``'s domain lacks a quantity or reward term the
            task needs (naming it and what is available).
    """
    domain = env_quantities(env_id)
    own = task.declared_quantities
    needed = set(task.quantities) | ({s.quantity for s in task.start} if start else set())
    if domain is not None:
        missing = sorted(needed - set(domain.quantities) - set(own))
        if missing:
            raise RmdslError(
                f"environment {env_id} does not provide quantit{'y' if len(missing) == 1 else 'ies'} "
                f"{', '.join(missing)}; available: {', '.join(sorted(set(domain.quantities) | set(own)))}"
            )
        missing_terms = sorted(set(task.machine.reward_terms) - domain.reward_terms - task.declared_terms)
        if missing_terms:
            raise RmdslError(
                f"environment {env_id} does not provide reward term(s) {', '.join(missing_terms)}; "
                f"available: {', '.join(sorted(domain.reward_terms | task.declared_terms))}"
            )
    out = {}
    for name in sorted(needed):
        if name in own:
            out[name] = own[name]
        elif domain is not None:
            out[name] = domain.quantities[name]
        else:
            out[name] = implicit_quantity(name)
    return out


def _names(model, objtype, count: int) -> list[str]:
    import mujoco

    return [mujoco.mj_id2name(model, objtype, i) or f"#{i}" for i in range(count)]


def _quat_rotate(q, v) -> np.ndarray:
    """``v`` rotated by the unit quaternion ``q`` (w, x, y, z), as MuJoCo's ``mju_rotVecQuat``."""
    w, x, y, z = (float(c) for c in q)
    u = np.array([x, y, z])
    v = np.asarray(v, dtype=np.float64)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


class QuantityReader:
    """Reads a task's quantities from one environment into its ``info``, and places its start.

    Args:
        env: The (possibly wrapped) environment.
        env_id: Its id (for messages).
        quantities: Name -> declaration of every quantity to read
            (:func:`task_quantities`).
        stepped: The quantities read after every step (what the labels
            need); the others are read at reset only (a start's). Default: all.

    Attributes:
        keys: Quantity -> the ``info`` key it is read from.
        computes: Whether some quantity is computed by rmdsl or a velocity
            is tracked (then :meth:`fill` must run after every step).

    Raises:
        SourceError: A source names something the environment lacks: a body,
            a site, an index beyond the observation, ``qpos`` or ``qvel``, or
            a MuJoCo source on an environment that is not MuJoCo. Located at
            the source, naming what the environment has.
    """

    def __init__(
        self, env: gym.Env, env_id: str, quantities: Mapping[str, Quantity], stepped: Iterable[str] | None = None
    ) -> None:
        self.env = env
        self.base = env.unwrapped
        self.env_id = env_id
        self.is_point = isinstance(self.base, PointMassEnv)
        self.is_mujoco = hasattr(self.base, "data") and hasattr(self.base, "model") and hasattr(self.base, "set_state")
        space = env.observation_space
        self.obs_size = int(space.shape[0]) if isinstance(space, gym.spaces.Box) and len(space.shape) == 1 else None
        self.quantities = {n: self._with_implicit_state(q) for n, q in quantities.items()}
        self.keys: dict[str, str] = {n: q.info_key for n, q in self.quantities.items()}
        for q in self.quantities.values():
            for s in q.sources:
                self._check(q, s)
        # Per source: the object (body or site id) it reads, resolved once.
        self._ids: dict[Source, int] = {}
        for q in self.quantities.values():
            for s in q.sources:
                if s.kind in ("body", "site"):
                    self._ids[s] = self._object_id(s.kind, str(s.key))
        every = tuple(self.quantities.values())
        step_names = set(self.quantities) if stepped is None else set(stepped) & set(self.quantities)
        self._stepped = tuple(q for q in every if q.name in step_names)
        # The step's work covers only the stepped quantities; a reset reads them all.
        self._phases = {}
        for phase, qs in (("step", self._stepped), ("reset", every)):
            used = [s for q in qs for s in q.sources]
            self._phases[phase] = (
                tuple((q.info_key, q.sources[0]) for q in qs if q.computed),
                tuple(q for q in qs if not q.computed and len(q.sources) > 1),
                self.is_mujoco and any(s.kind in ("body", "site") for s in used),
            )
        # Bodies and sites whose velocity is read after steps: their position at the previous reset or step.
        self._tracked = tuple(sorted({(s.kind, self._ids[s]) for q in self._stepped for s in q.sources if s.is_velocity}))
        self._computed = self._phases["step"][0]
        self.computes = bool(self._computed or self._tracked)
        self._step_readers = self._reset_readers = None
        self._fill: Callable[[dict, object], dict] | None = None
        self._kin = None
        self._tracked_arrays: tuple = ()
        self._now: list = []
        self._prev: list = []
        self._fallbacks = {q.info_key for q in every if not q.computed and len(q.sources) > 1}

    #: Bound to the live environment's arrays: rebuilt after unpickling, never pickled.
    _BOUND = ("_step_readers", "_reset_readers", "_fill", "_kin", "_tracked_arrays")

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in self._BOUND}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._step_readers = self._reset_readers = self._fill = self._kin = None
        self._tracked_arrays = ()

    # -- checks ---------------------------------------------------------------
    def _with_implicit_state(self, q: Quantity) -> Quantity:
        """An undeclared name (``info`` key of that name) with the legacy ``qpos``/``qvel`` stand-ins added."""
        if not q.implicit or q.name not in _IMPLICIT_STATE or not (self.is_mujoco or self.is_point):
            return q
        kind, index = _IMPLICIT_STATE[q.name]
        if index == 1 and self.is_mujoco:
            model = self.base.model
            if not (model.njnt > 0 and int(model.jnt_type[0]) == 0):  # mjJNT_FREE: qpos starts with x, y
                return q
        if index == 1 and self.is_point and self.base.dim < 2:
            return q
        return Quantity(q.name, q.sources + (Source(kind, index),), implicit=True)

    def _check(self, q: Quantity, s: Source) -> None:
        env = self.env_id
        if s.kind == "obs":
            if self.obs_size is None:
                raise q.error(f"obs[...] needs a flat Box observation; {env}'s is {self.env.observation_space}", s)
            if s.key >= self.obs_size:  # type: ignore[operator]
                raise q.error(f"{s} is outside the observation: {env}'s observation has {self.obs_size} elements "
                              f"(obs[0] to obs[{self.obs_size - 1}])", s)
        elif s.kind in ("qpos", "qvel"):
            if not (self.is_mujoco or self.is_point):
                raise q.error(f"{s.kind}[...] needs a MuJoCo environment (or rmdsl's point mass); {env} is neither", s,
                              'read it from info["key"] or obs[i] instead')
            size = self.base.dim if self.is_point else (self.base.model.nq if s.kind == "qpos" else self.base.model.nv)
            if s.key >= size:  # type: ignore[operator]
                raise q.error(f"{s} is outside {s.kind}: {env} has {size} ({s.kind}[0] to {s.kind}[{size - 1}])", s)
        elif s.kind in ("body", "site"):
            if not self.is_mujoco:
                raise q.error(f"{s.kind}[...] needs a MuJoCo environment; {env} is not one", s,
                              'read it from info["key"] or obs[i] instead')
            self._object_id(s.kind, str(s.key), q, s)

    def _object_id(self, kind: str, name: str, q: Quantity | None = None, s: Source | None = None) -> int:
        import mujoco

        model = self.base.model
        objtype = mujoco.mjtObj.mjOBJ_BODY if kind == "body" else mujoco.mjtObj.mjOBJ_SITE
        i = mujoco.mj_name2id(model, objtype, name)
        if i < 0 and q is not None:
            known = _names(model, objtype, model.nbody if kind == "body" else model.nsite)
            if kind == "body":
                known = known[1:]  # the world body
            plural = "bodies" if kind == "body" else "sites"
            have = f"its {plural}: {', '.join(known)}" if known else f"it has no {plural}"
            hint = did_you_mean(name, known, "; ")
            raise q.error(f"{self.env_id} has no {kind} {name!r}", s, have + hint)
        return i

    # -- reading --------------------------------------------------------------
    def _bind(self) -> None:
        """Compiles the readers of every source against the environment's arrays (at each reset: cheap).

        The step's readers are closures over MuJoCo's arrays (views that stay
        valid while the env keeps its ``data``), so a step costs a forward
        kinematics pass where bodies or sites are read, and a few Python
        operations per quantity.
        """
        base = self.base
        slots = {obj: k for k, obj in enumerate(self._tracked)}
        now: list = [None] * len(slots)
        # Kept across a rebinding (after unpickling, the last step's positions still count).
        prev: list = self._prev if len(self._prev) == len(slots) else [None] * len(slots)
        tracked = []
        if self.is_mujoco:
            import mujoco

            data = base.data
            arrays = {"body": data.xpos, "site": data.site_xpos, "qpos": data.qpos, "qvel": data.qvel}
            tracked = [(slot, arrays[kind], i) for (kind, i), slot in slots.items()]
            self._kin = (mujoco.mj_kinematics, base.model, data)
            dt = float(base.dt) if slots else 1.0  # Gymnasium's dt: model.opt.timestep * frame_skip
        else:
            arrays, self._kin, dt = {}, None, 1.0

        def reader(s: Source, at_reset: bool) -> Callable[[object], float]:
            kind, key = s.kind, s.key
            if kind == "obs":
                return lambda obs, i=key: float(obs[i])
            if kind in ("qpos", "qvel") and self.is_point:
                attr = "position" if kind == "qpos" else "velocity"
                return lambda obs, i=key, attr=attr: float(getattr(base, attr)[i])
            if kind in ("qpos", "qvel"):
                return lambda obs, a=arrays[kind], i=key: a.item(i)
            i, axis = self._ids[s], s.axis
            if not s.is_velocity:
                return lambda obs, a=arrays[kind], i=i, axis=axis: a.item(i, axis)
            if at_reset:
                return lambda obs, kind=kind, i=i, axis=axis: float(self._instant_velocity(kind, i)[axis])
            slot = slots[(kind, i)]
            # Divided, not multiplied by 1 / dt: the same rounding as Gymnasium's (after - before) / dt.
            return lambda obs, slot=slot, axis=axis: (now[slot][axis] - prev[slot][axis]) / dt

        def compile_readers(phase: str):
            computed, fallbacks, kinematics = self._phases[phase]
            at_reset = phase == "reset"
            return (tuple((key, reader(s, at_reset)) for key, s in computed),
                    tuple((q.info_key, reader(q.sources[1], at_reset)) for q in fallbacks),
                    kinematics)

        self._step_readers = compile_readers("step")
        self._reset_readers = compile_readers("reset")
        self._tracked_arrays = tuple(tracked)
        self._now, self._prev = now, prev
        self._fill = self._step_fill()

    def _instant_velocity(self, kind: str, i: int) -> np.ndarray:
        import mujoco

        out = np.zeros(6)
        objtype = mujoco.mjtObj.mjOBJ_BODY if kind == "body" else mujoco.mjtObj.mjOBJ_SITE
        mujoco.mj_objectVelocity(self.base.model, self.base.data, objtype, i, out, 0)
        return out[3:]  # [rotational; linear], world frame

    def _step_fill(self) -> Callable[[dict, object], dict]:
        """The step's :meth:`fill`, one closure over the bound readers (it runs after every step)."""
        computed, fallbacks, kinematic = self._step_readers
        kin, tracked, now, prev = self._kin, self._tracked_arrays, self._now, self._prev
        kinematics, model, data = kin if kin is not None and kinematic else (None, None, None)
        # kinematics: after mj_step, data.xpos is of the last substep's start; it is recomputed for the state reached.
        if not tracked and not fallbacks:
            # The common case (positions of bodies, elements of the observation): the least work per step.
            if kinematics is None:
                def fill(info: dict, obs) -> dict:
                    for key, read in computed:
                        info[key] = read(obs)
                    return info
            else:
                def fill(info: dict, obs) -> dict:
                    kinematics(model, data)
                    for key, read in computed:
                        info[key] = read(obs)
                    return info
            return fill

        def fill(info: dict, obs) -> dict:
            if kinematics is not None:
                kinematics(model, data)
            for slot, a, i in tracked:
                now[slot] = a[i].tolist()
            for key, read in computed:
                info[key] = read(obs)
            for key, read in fallbacks:
                if key not in info:
                    info[key] = read(obs)
            prev[:] = now
            return info

        return fill

    def fill(self, info: dict, obs) -> dict:
        """After a step: writes the computed quantities into ``info`` and fills missing ``info`` keys.

        ``info`` keys that stay missing (no other source) are left out: see
        :meth:`check_step_info`.
        """
        return self.step_function()(info, obs)

    def step_function(self) -> Callable[[dict, object], dict]:
        """:meth:`fill` as a function bound to the environment's arrays, for a caller's hot loop.

        It stays valid until the next reset (which binds again).
        """
        if self._fill is None:
            self._bind()
        return self._fill

    def missing(self, info: Mapping[str, object]) -> str | None:
        """The first ``info`` key a stepped quantity without fallback reads that ``info`` lacks, or ``None``."""
        for q in self._stepped:
            if q.info_key not in info and not q.computed and q.info_key not in self._fallbacks:
                return q.info_key
        return None

    def check_step_info(self, info: Mapping[str, object]) -> None:
        """Raises the located error for a key that a step's ``info`` lacks.

        Raises:
            SourceError: ``info`` lacks a key a quantity is read from and the
                quantity has no other source (located at its declaration,
                naming the keys ``info`` has).
        """
        key = self.missing(info)
        if key is None:
            return
        q = next(q for q in self.quantities.values() if q.info_key == key)
        have = ", ".join(sorted(str(k) for k in info if not str(k).startswith("rm_"))) or "nothing"
        if q.implicit:  # declared nowhere: there is no declaration to point at
            raise RmdslError(f"the task reads {q.name!r}, which is not declared, and {self.env_id}'s step info has no "
                             f"key {key!r}; its info has: {have} (declare it, e.g. `quantity {q.name} = obs[0]`)")
        raise q.error(f"{self.env_id}'s step info has no key {key!r}", q.sources[0], f"its info has: {have}")

    def at_reset(self, info: dict, obs) -> dict:
        """After a reset (and placement): the quantities into ``info``; velocities start from here.

        ``info`` keys missing at reset come from the next source, else are
        NaN (the labels at reset are reported, never consumed).
        """
        self._bind()
        computed, fallbacks, kinematic = self._reset_readers
        kin = self._kin
        if kin is not None and (kinematic or self._tracked_arrays):
            kin[0](kin[1], kin[2])
        for slot, a, i in self._tracked_arrays:
            self._now[slot] = a[i].tolist()
        for key, read in computed:
            info[key] = read(obs)
        for key, read in fallbacks:
            if key not in info:
                info[key] = read(obs)
        for key in self.keys.values():
            info.setdefault(key, math.nan)
        self._prev[:] = self._now
        return info

    # -- placing --------------------------------------------------------------
    def placer(self, name: str) -> Callable[[np.ndarray, float], None] | None:
        """How to place quantity ``name`` (a function shifting a ``qpos`` copy), or ``None`` when it cannot be placed.

        See :mod:`rmdsl.compiler.quantities` (start states) for which
        quantities can be placed.
        """
        q = self.quantities.get(name)
        if q is None or not (self.is_mujoco or self.is_point):
            return None
        for s in q.sources:
            if s.kind == "qpos":
                index = int(s.key)

                def set_coordinate(qpos: np.ndarray, value: float, i=index) -> None:
                    qpos[i] = value

                return set_coordinate
            if s.kind in ("body", "site") and not s.is_velocity and self.is_mujoco:
                joint = self._root_translation(s)
                if joint is not None:
                    index, scale = joint

                    def shift(qpos: np.ndarray, value: float, s=s, i=index, k=scale) -> None:
                        data = self.base.data
                        current = (data.xpos if s.kind == "body" else data.site_xpos)[self._ids[s], s.axis]
                        qpos[i] += (value - float(current)) / k

                    return shift
        return None

    def _root_translation(self, s: Source) -> tuple[int, float] | None:
        """The ``qpos`` coordinate that moves ``s`` along its axis and how far per unit, or ``None``."""
        model = self.base.model
        body = self._ids[s] if s.kind == "body" else int(model.site_bodyid[self._ids[s]])
        while body > 0 and int(model.body_parentid[body]) != 0:
            body = int(model.body_parentid[body])
        if body <= 0:
            return None
        first, count = int(model.body_jntadr[body]), int(model.body_jntnum[body])
        for j in range(first, first + count):
            kind = int(model.jnt_type[j])
            if kind == 0:  # mjJNT_FREE: qpos holds the world position first
                return int(model.jnt_qposadr[j]) + s.axis, 1.0
            if kind != 2:  # a hinge or ball joint: later slides move along rotated axes
                return None
            axis = _quat_rotate(model.body_quat[body], model.jnt_axis[j])
            others = [abs(axis[k]) for k in range(3) if k != s.axis]
            if abs(abs(axis[s.axis]) - 1.0) < 1e-9 and max(others) < 1e-9:
                return int(model.jnt_qposadr[j]), float(axis[s.axis])
        return None

    def place(self, position: Mapping[str, float]) -> None:
        """Moves the robot so that each quantity of ``position`` takes its value (after a reset).

        Raises:
            RmdslError: A quantity cannot be placed (callers check first).
        """
        base = self.base
        placers = {}
        for name in position:
            p = self.placer(name)
            if p is None:  # pragma: no cover - check_placeable refuses this first
                raise RmdslError(f"cannot set the start of {name!r} in {self.env_id}")
            placers[name] = p
        if self.is_point:
            pos = base.position
            for name, value in position.items():
                placers[name](pos, value)
            base.set_position(pos)
            return
        qpos, qvel = base.data.qpos.copy(), base.data.qvel.copy()
        if self._phases["reset"][2]:
            import mujoco

            mujoco.mj_kinematics(base.model, base.data)  # positions of the state reset left
        for name, value in position.items():
            placers[name](qpos, value)
        base.set_state(qpos, qvel)

    def placeable(self, position: tuple[str, ...]) -> tuple[str, ...]:
        """Those of the ``position`` quantities that can be placed."""
        return tuple(q for q in position if self.placer(q) is not None)


"""A cheap point-mass domain that speaks the MuJoCo locomotion info dialect.

Reward-machine task files read their propositions from the ``info`` dict of
Gymnasium's MuJoCo environments (``x_position``, ``x_velocity``,
``distance_from_origin``, ...).  Training on HalfCheetah or Ant is far too slow
for unit tests and quick learner sanity checks, so this module provides a point
mass whose ``info`` keys match HalfCheetah-v5 (``dim=1``) and Ant-v5
(``dim=2``).  The same task file can therefore be run against this toy domain
first and against the real robot later.

Dynamics are first order: the action is a velocity command, there is no
inertia, and the mass is stopped by walls at ``±bounds`` on every axis.

Example:
    >>> env = PointMassEnv(dim=1)
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(np.ones(1, dtype=np.float32))
    >>> round(info["x_position"], 6)
    0.1
"""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

__all__ = ["PointMassEnv"]


def _positive_float(name: str, value: Any) -> float:
    """Coerce ``value`` to a finite, strictly positive float.

    Args:
        name: Argument name, used in the error message.
        value: Candidate value.

    Returns:
        ``value`` as a Python float.

    Raises:
        ValueError: If ``value`` is not a finite number greater than zero.
    """
    # bool is an int subclass; True silently meaning 1.0 would hide a bug.
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not math.isfinite(result) or result <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return result


def _nonnegative_float(name: str, value: Any) -> float:
    """Coerce ``value`` to a finite, non-negative float.

    Args:
        name: Argument name, used in the error message.
        value: Candidate value.

    Returns:
        ``value`` as a Python float.

    Raises:
        ValueError: If ``value`` is not a finite number greater than or equal
            to zero.
    """
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a non-negative number, got {value!r}"
        ) from None
    if not math.isfinite(result) or result < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return result


class PointMassEnv(gymnasium.Env):
    """Point mass on a line or a plane, driven by velocity commands.

    Each step the action is clipped to ``[-1, 1]`` per axis, scaled by
    ``max_speed`` and integrated for ``dt`` seconds; the resulting position is
    clipped to ``[-bounds, bounds]``.  When a wall stops the mass, the reported
    velocity is the displacement actually achieved divided by ``dt`` (as
    MuJoCo's ``x_velocity`` is), so pushing into a wall earns no forward
    reward.

    The reward mirrors HalfCheetah-v5 with ``forward_reward_weight=1``::

        reward = x_velocity - ctrl_cost_weight * sum(clip(action, -1, 1) ** 2)

    The episode never terminates; a time limit is expected to come from the
    ``TimeLimit`` wrapper added at registration, as for the MuJoCo envs.

    Observation layout is ``[position (dim), velocity (dim)]`` or only
    ``velocity (dim)`` when ``exclude_current_positions_from_observation`` is
    true.

    Step ``info`` keys: ``x_position``, ``x_velocity``, ``reward_forward``,
    ``reward_ctrl`` and, for ``dim=2``, also ``y_position``, ``y_velocity`` and
    ``distance_from_origin``.  Reset ``info`` holds only the position keys
    (plus ``distance_from_origin`` in 2D), like HalfCheetah-v5 and Ant-v5.

    Attributes:
        dim: Number of spatial axes (1 or 2).
        max_speed: Speed reached by a unit action on one axis.
        dt: Integration step in seconds.
        ctrl_cost_weight: Weight of the quadratic control cost.
        bounds: Half-width of the square (or segment) the mass lives in.
        reset_noise_scale: Half-width of the uniform noise added to the start
            position on reset.
        render_mode: ``None`` or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    # Rendering geometry, in pixels.  Kept small so rendering stays cheap
    # enough to record videos inside tests.
    _RENDER_SIZE_1D = (100, 400)  # (height, width)
    _RENDER_SIZE_2D = (200, 200)
    _POINT_RADIUS = 5

    def __init__(
        self,
        dim: int = 1,
        max_speed: float = 1.0,
        dt: float = 0.1,
        ctrl_cost_weight: float = 0.1,
        bounds: float = 20.0,
        reset_noise_scale: float = 0.0,
        render_mode: str | None = None,
        exclude_current_positions_from_observation: bool = False,
        terminate_when_unhealthy: bool = False,
    ) -> None:
        """Create the environment.

        Args:
            dim: Number of spatial axes, 1 (HalfCheetah-like) or 2 (Ant-like).
            max_speed: Speed per axis produced by an action of magnitude 1.
            dt: Duration of one step in seconds.
            ctrl_cost_weight: Weight of the quadratic control cost; 0 disables
                it.
            bounds: The mass is confined to ``[-bounds, bounds]`` per axis.
            reset_noise_scale: Start positions are drawn uniformly from
                ``[-reset_noise_scale, reset_noise_scale]`` per axis (then
                clipped to the bounds); 0 gives a deterministic start at the
                origin.
            render_mode: ``None`` or ``"rgb_array"``.
            exclude_current_positions_from_observation: If true, the
                observation holds only the velocity, as with the MuJoCo envs'
                flag of the same name; positions stay available in ``info``.
            terminate_when_unhealthy: Accepted so that Ant task files (which
                turn the Ant's own termination off) run on the point mass
                unchanged; the point mass never ends an episode itself, so
                only ``False`` is valid.

        Raises:
            ValueError: If any argument is out of its valid range.
        """
        super().__init__()
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim not in (1, 2):
            raise ValueError(f"dim must be 1 or 2, got {dim!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )

        self.dim = int(dim)
        self.max_speed = _positive_float("max_speed", max_speed)
        self.dt = _positive_float("dt", dt)
        self.ctrl_cost_weight = _nonnegative_float("ctrl_cost_weight", ctrl_cost_weight)
        self.bounds = _positive_float("bounds", bounds)
        self.reset_noise_scale = _nonnegative_float("reset_noise_scale", reset_noise_scale)
        self.render_mode = render_mode
        self._exclude_positions = bool(exclude_current_positions_from_observation)
        if terminate_when_unhealthy is not False:
            raise ValueError(f"terminate_when_unhealthy must be false: a point mass cannot fall (got {terminate_when_unhealthy!r})")

        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(self.dim,), dtype=np.float32)
        pos_high = np.full(self.dim, self.bounds, dtype=np.float32)
        vel_high = np.full(self.dim, self.max_speed, dtype=np.float32)
        obs_high = vel_high if self._exclude_positions else np.concatenate([pos_high, vel_high])
        self.observation_space = spaces.Box(low=-obs_high, high=obs_high, dtype=np.float32)

        # State lives in plain Python floats: for one or two axes, scalar
        # arithmetic is several times cheaper than numpy's per-call overhead,
        # which is what keeps the raw step fast.
        self._pos = [0.0] * self.dim
        self._vel = [0.0] * self.dim
        self._action_shape = (self.dim,)

        self._background: np.ndarray | None = None
        self._disk_offsets: tuple[np.ndarray, np.ndarray] | None = None
        # What show_task() asked to draw, and the half-width of the square shown (the arena by default).
        self._points: list[tuple[float, ...]] = []
        self._regions: list[tuple[tuple[int, int, int], Any]] = []
        self._view = self.bounds

    # ------------------------------------------------------------------ state

    @property
    def position(self) -> np.ndarray:
        """Current position as a fresh float64 array of shape ``(dim,)``."""
        return np.array(self._pos, dtype=np.float64)

    @property
    def velocity(self) -> np.ndarray:
        """Velocity achieved in the last step, float64 array of shape ``(dim,)``."""
        return np.array(self._vel, dtype=np.float64)

    def set_position(self, pos: Any) -> None:
        """Teleport the mass; the velocity is left unchanged.

        Args:
            pos: Sequence or array of ``dim`` finite numbers within
                ``[-bounds, bounds]``.

        Raises:
            ValueError: If ``pos`` has the wrong length or holds non-finite or
                out-of-bounds values.
        """
        self._pos = self._validated_position(pos, "pos")

    def _validated_position(self, pos: Any, name: str) -> list[float]:
        """Check a user-supplied position and return it as a list of floats.

        Args:
            pos: Candidate position.
            name: How to refer to the value in error messages.

        Returns:
            The position as ``dim`` Python floats.

        Raises:
            ValueError: If the shape, finiteness or bounds are wrong.
        """
        try:
            arr = np.asarray(pos, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be numeric, got {pos!r}") from None
        if arr.shape != self._action_shape:
            raise ValueError(
                f"{name} must have length {self.dim} (shape {self._action_shape}), "
                f"got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {arr.tolist()}")
        # Rejecting rather than clipping: a start state outside the arena is
        # almost certainly a mistake in the caller's start-state distribution.
        if np.any(np.abs(arr) > self.bounds):
            raise ValueError(
                f"{name} must lie within [-{self.bounds}, {self.bounds}], got {arr.tolist()}"
            )
        return arr.tolist()

    # ------------------------------------------------------------- gym API

    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode at rest.

        Args:
            seed: Seed for ``self.np_random`` (see ``gymnasium.Env.reset``).
            options: Optional dict.  ``{"position": [...]}`` places the mass
                exactly there (no noise is drawn).  Other keys are rejected so
                that a misspelt option cannot silently fall back to the
                default start.

        Returns:
            The first observation and the reset info dict.

        Raises:
            ValueError: If ``options`` has unknown keys or a bad position.
        """
        super().reset(seed=seed)
        options = {} if options is None else options
        unknown = set(options) - {"position"}
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; supported: ['position']"
            )

        if "position" in options:
            self._pos = self._validated_position(options["position"], 'options["position"]')
        elif self.reset_noise_scale > 0.0:
            noise = self.np_random.uniform(
                -self.reset_noise_scale, self.reset_noise_scale, size=self.dim
            )
            self._pos = np.clip(noise, -self.bounds, self.bounds).tolist()
        else:
            self._pos = [0.0] * self.dim
        self._vel = [0.0] * self.dim

        return self._get_obs(), self._get_reset_info()

    def step(
        self, action: Any
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply one velocity command for ``dt`` seconds.

        Args:
            action: Array-like of shape ``(dim,)``.  Values outside ``[-1, 1]``
                are clipped, as the MuJoCo envs' actuator ctrl ranges do.

        Returns:
            ``(observation, reward, terminated, truncated, info)``;
            ``terminated`` and ``truncated`` are always ``False``.

        Raises:
            ValueError: If ``action`` has the wrong shape or is not finite.
        """
        act = np.asarray(action, dtype=np.float64)
        if act.shape != self._action_shape:
            raise ValueError(
                f"action must have shape {self._action_shape}, got shape {act.shape}"
            )

        values = act.tolist()
        # NaN would propagate into the state and poison every later step, so
        # fail at the source, before any axis moves.
        if not all(map(math.isfinite, values)):
            raise ValueError(f"action must be finite, got {values}")
        max_speed = self.max_speed
        dt = self.dt
        bounds = self.bounds
        pos = self._pos
        vel = self._vel
        ctrl_sq = 0.0
        for i, a in enumerate(values):
            a = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)
            ctrl_sq += a * a
            v = a * max_speed
            old = pos[i]
            new = old + v * dt
            if new > bounds or new < -bounds:
                new = bounds if new > 0.0 else -bounds
                # Report what the wall let through; clamp against rounding so
                # the observation never leaves its declared Box.
                v = (new - old) / dt
                v = -max_speed if v < -max_speed else (max_speed if v > max_speed else v)
            pos[i] = new
            vel[i] = v

        reward_forward = vel[0]
        reward_ctrl = -self.ctrl_cost_weight * ctrl_sq
        reward = reward_forward + reward_ctrl

        if self.dim == 1:
            info = {
                "x_position": pos[0],
                "x_velocity": vel[0],
                "reward_forward": reward_forward,
                "reward_ctrl": reward_ctrl,
            }
        else:
            info = {
                "x_position": pos[0],
                "y_position": pos[1],
                "distance_from_origin": math.hypot(pos[0], pos[1]),
                "x_velocity": vel[0],
                "y_velocity": vel[1],
                "reward_forward": reward_forward,
                "reward_ctrl": reward_ctrl,
            }
        return self._get_obs(), reward, False, False, info

    def _get_obs(self) -> np.ndarray:
        """Build a fresh observation array (callers may keep references)."""
        if self._exclude_positions:
            return np.array(self._vel, dtype=np.float32)
        return np.array(self._pos + self._vel, dtype=np.float32)

    def _get_reset_info(self) -> dict[str, Any]:
        """Reset info with the same keys as HalfCheetah-v5 / Ant-v5."""
        if self.dim == 1:
            return {"x_position": self._pos[0]}
        x, y = self._pos
        return {"x_position": x, "y_position": y, "distance_from_origin": math.hypot(x, y)}

    # ------------------------------------------------------------ rendering

    def render(self) -> np.ndarray | None:
        """Draw the arena and the mass.

        Returns:
            An ``(H, W, 3)`` uint8 image when ``render_mode == "rgb_array"``
            (400x100 for ``dim=1``, 200x200 for ``dim=2``), else ``None``.
        """
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render_mode; construct PointMassEnv "
                'with render_mode="rgb_array" to get images.'
            )
            return None

        if self._background is None:
            self._background = self._make_background()
            r = self._POINT_RADIUS
            yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
            inside = xx * xx + yy * yy <= r * r
            self._disk_offsets = (yy[inside], xx[inside])

        img = self._background.copy()
        height, width = img.shape[:2]
        col = self._to_pixel(self._pos[0], width)
        # Image rows grow downwards, so flip y to keep +y pointing up.
        row = height // 2 if self.dim == 1 else height - 1 - self._to_pixel(self._pos[1], height)
        dy, dx = self._disk_offsets
        rows = np.clip(row + dy, 0, height - 1)
        cols = np.clip(col + dx, 0, width - 1)
        img[rows, cols] = (220, 40, 40)
        return img

    def show_task(self, points, regions) -> None:
        """Draws a task's points and regions in every later frame, zoomed to them.

        Args:
            points: ``(name, coordinates)`` pairs (names are not drawn: the
                frames are too small for text).
            regions: ``(rgb, region)`` pairs, each region a
                :class:`rmdsl.compiler.regions.Interval`,
                :class:`~rmdsl.compiler.regions.Ball` or
                :class:`~rmdsl.compiler.regions.Box` over the position axes;
                drawn as a tint with its boundary in ``rgb``.

        The frame shows the square (or segment) that holds every finite
        bound with a margin of half their spread, at most the arena; the
        mass is drawn at the frame's edge while it is outside.
        """
        from rmdsl.compiler.regions import Ball, Box

        self._points = [tuple(float(c) for c in coords) for _, coords in points]
        self._regions = list(regions)
        finite = [abs(c) for p in self._points for c in p]
        for _, r in self._regions:
            if isinstance(r, Ball):
                finite += [abs(c) + r.radius for c in r.centre]
            elif isinstance(r, Box):
                finite += [abs(b) for b in r.low + r.high if math.isfinite(b)]
            else:
                finite += [abs(b) for b in (r.low, r.high) if math.isfinite(b)]
        reach = max(finite, default=0.0)
        self._view = self.bounds if reach == 0 else min(self.bounds, 1.5 * reach + 1.0)
        self._background = None

    def _to_pixel(self, coord: float, extent: int) -> int:
        """Map a coordinate in the shown ``[-view, view]`` to a pixel index."""
        frac = (coord + self._view) / (2.0 * self._view)
        return int(round(frac * (extent - 1)))

    def _make_background(self) -> np.ndarray:
        """White canvas with grey axes through the origin, and the task's regions and points."""
        from rmdsl.compiler.regions import Ball, Box

        height, width = self._RENDER_SIZE_1D if self.dim == 1 else self._RENDER_SIZE_2D
        img = np.full((height, width, 3), 255, dtype=np.uint8)
        # Pixel centres in world coordinates (rows grow downwards, so y is flipped).
        xs = (np.arange(width) / (width - 1) * 2 - 1) * self._view
        ys = (1 - np.arange(height) / (height - 1) * 2) * self._view
        for rgb, region in self._regions:
            colour = np.asarray(rgb, dtype=np.float64)
            if isinstance(region, Ball):
                cx = region.centre[0]
                cy = region.centre[1] if self.dim == 2 else 0.0
                gy, gx = (ys[:, None] - cy if self.dim == 2 else np.zeros((height, 1))), xs[None, :] - cx
                d = np.sqrt(gx * gx + gy * gy)
                inside = d <= region.radius
                edge = np.abs(d - region.radius) <= self._view / width * 1.5
            elif isinstance(region, Box):
                axes = [np.broadcast_to(xs[None, :], (height, width))]
                if self.dim == 2:
                    axes.append(np.broadcast_to(ys[:, None], (height, width)))
                inside = np.ones((height, width), dtype=bool)
                for k, q in enumerate(axes):
                    inside &= (q >= region.low[k]) & (q <= region.high[k])
                # The border: inside pixels with a neighbour outside (a 1-pixel ring).
                padded = np.pad(inside, 1, constant_values=False)
                interior = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
                edge = inside & ~interior
            else:
                q = np.broadcast_to(xs[None, :] if region.axis == 0 else ys[:, None], (height, width))
                inside = (q >= region.low) & (q <= region.high)
                step = 2 * self._view / (width if region.axis == 0 else height)
                edge = np.zeros_like(inside)
                for b in (region.low, region.high):
                    if math.isfinite(b):
                        edge |= np.abs(q - b) <= step * 0.75
            img[inside] = (0.75 * img[inside] + 0.25 * colour).astype(np.uint8)
            img[edge] = rgb
        grey = (180, 180, 180)
        if self.dim == 1:
            img[height // 2, :] = grey
        else:
            img[height - 1 - self._to_pixel(0.0, height), :] = grey
        img[:, self._to_pixel(0.0, width)] = grey
        ink = (60, 60, 60)
        for p in self._points:
            col = self._to_pixel(p[0], width)
            if not 0 <= col < width:
                continue
            if self.dim == 1:
                img[height // 2 - 12 : height // 2 + 13, max(col - 1, 0) : col + 2] = ink
            else:
                row = height - 1 - self._to_pixel(p[1], height)
                if 0 <= row < height:
                    img[max(row - 4, 0) : row + 5, col] = ink
                    img[row, max(col - 4, 0) : col + 5] = ink
        return img

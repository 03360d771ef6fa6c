"""Frames of a task's environment that show the task: a camera on the robot, the task's points and regions.

:func:`task_marks` collects what a task places in space: its named points
(``point A = ...``) and its propositions' regions, which come from
:mod:`rmdsl.compiler.regions` (the one owner of that geometry): a threshold
on a position quantity is a half-space bounded by a plane, ``near(P, r)`` a
disc (a segment on a line). :func:`task_view` returns a view that draws them:

* MuJoCo environments (:class:`MujocoView`) render with their own
  :class:`mujoco.Renderer` and a camera that tracks the robot's root body
  when it can move (Half-Cheetah, Ant, Hopper, ...) or frames the whole model
  when it is fixed (Reacher, Pusher). Points are poles with a ball on top,
  a threshold's boundary is a translucent wall and the half-space a tint on
  the floor, a disc a translucent flat cylinder; all are user geoms added to
  the scene after :func:`mujoco.mjv_updateScene`, so they never touch the
  physics.
* The point mass (:class:`PointMassView`) draws them itself
  (:meth:`rmdsl.envs.point_mass.PointMassEnv.show_task`).
* Any other environment gets its own ``render()`` unchanged.

Deliberate deviations, for speed on software OpenGL (Mesa's llvmpipe, the
usual renderer without a GPU): shadows and reflections are off; with them a
frame costs about ten times as long. The position quantities are drawn on
the world's axes in order (the first on x, the second on y), which is what
every shipped MuJoCo domain declares (a root's ``qpos`` or a body's world
position); a declared position on another axis would be drawn on the wrong
one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rmdsl.compiler.regions import Ball, Box, Interval, Region, proposition_regions, regions_scale
from rmdsl.errors import RmdslError

__all__ = ["PROPOSITION_COLOURS", "MujocoView", "PointMassView", "TaskMarks", "task_marks", "task_view"]

#: RGB colour of the ``k``-th proposition's region (cycled), as in the overlay's list of true propositions.
PROPOSITION_COLOURS = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
)
#: RGB colour of a point's marker.
POINT_COLOUR = (60, 60, 60)


def proposition_colour(index: int) -> tuple[int, int, int]:
    """The colour of proposition ``index`` (machine order)."""
    return PROPOSITION_COLOURS[index % len(PROPOSITION_COLOURS)]


@dataclass(frozen=True)
class TaskMarks:
    """What a task places in space.

    Attributes:
        points: ``(name, coordinates)`` of each named point, one coordinate per
            position quantity it was written with.
        regions: ``(proposition index, name, region)`` of each proposition that
            has a region.
        dim: The number of position quantities.
        scale: A length scale of the regions (:func:`rmdsl.compiler.regions.regions_scale`).
    """

    points: tuple[tuple[str, tuple[float, ...]], ...]
    regions: tuple[tuple[int, str, Region], ...]
    dim: int
    scale: float


def task_marks(task, position: tuple[str, ...]) -> TaskMarks:
    """The points and regions of ``task`` over its ``position`` quantities (see :class:`TaskMarks`)."""
    regions = proposition_regions(task.label_plan, position)
    props = task.machine.propositions
    shown = tuple((k, props[k], r) for k, r in enumerate(regions) if r is not None)
    points = tuple((name, tuple(float(c) for c in coords)) for name, coords in task.points.items())
    return TaskMarks(points, shown, len(position), regions_scale(regions))


def _world(coords: tuple[float, ...], z: float = 0.0) -> np.ndarray:
    """Position coordinates on the world's x (and y), at height ``z``."""
    out = np.array([0.0, 0.0, z])
    out[: min(2, len(coords))] = coords[:2]
    return out


class MujocoView:
    """Frames of a MuJoCo environment with a camera on the robot and the task's marks in the scene.

    Args:
        base: The MuJoCo environment (``env.unwrapped``: it has ``model`` and ``data``).
        marks: What to draw (:func:`task_marks`).
        width: Frame width in pixels.
        height: Frame height in pixels.

    Attributes:
        renderer: The :class:`mujoco.Renderer` (tests read its scene's camera).
        camera: The :class:`mujoco.MjvCamera`.
        tracking: Whether the camera follows the root body.
    """

    def __init__(self, base, marks: TaskMarks, width: int = 640, height: int = 352) -> None:
        import mujoco

        self._mujoco = mujoco
        self.model, self.data = base.model, base.data
        self.marks = marks
        try:
            self.renderer = mujoco.Renderer(self.model, height, width, max_geom=self.model.ngeom + 64 + 4 * (
                len(marks.points) + len(marks.regions)))
        except Exception as exc:  # GL errors differ by backend
            from rmdsl.envs.offscreen import OFFSCREEN_HINT

            raise RmdslError(f"cannot start offscreen rendering ({type(exc).__name__}: {exc}). {OFFSCREEN_HINT}") from None
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.camera = mujoco.MjvCamera()
        # A root that slides or floats moves the robot through the world: follow it. A fixed
        # root (an arm on a table) stays where it is: frame the whole model once.
        root_joints = [int(self.model.jnt_type[self.model.body_jntadr[1] + j]) for j in range(int(self.model.body_jntnum[1]))] \
            if self.model.nbody > 1 else []
        moving = (int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        self.tracking = any(t in moving for t in root_joints)
        extent = float(self.model.stat.extent)
        # The marks' size: an eighth of the model's extent (1 for Half-Cheetah and Ant).
        self._size = extent / 8
        if self.tracking:
            self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            self.camera.trackbodyid = 1
            # Far enough for the robot (4 m, Gymnasium's choice for the cheetah; three times the
            # root's height, so a tall robot such as the Hopper stays in the frame) and the task's
            # regions around it; a side view on a line, a view from above on a plane.
            root_height = abs(float(self.data.xpos[1][2]))
            self.camera.distance = max(4.0 * self._size, 3.0 * root_height, (1.5 if marks.dim == 1 else 2.0) * marks.scale)
            self.camera.elevation = -15.0 if marks.dim == 1 else -65.0
            self.camera.azimuth = 90.0
        else:
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            mujoco.mjv_defaultFreeCamera(self.model, self.camera)
            self.camera.elevation = -60.0
            self.camera.azimuth = 90.0
        self._geoms = self._marker_geoms()

    def _marker_geoms(self) -> list[tuple]:
        """``(type, size, pos, mat, rgba)`` of each marker geom, in world coordinates (fixed for the episode)."""
        mj = self._mujoco.mjtGeom
        s = self._size
        eye = np.eye(3).ravel()
        out: list[tuple] = []  # (type, size, pos, mat, rgba, label)
        # How far a half-space's floor tint reaches: past every finite bound by the task's scale.
        bounds = [abs(v) for _, coords in self.marks.points for v in coords] + [self.marks.scale]
        reach = max(bounds) + self.marks.scale
        for name, coords in self.marks.points:
            out.append((mj.mjGEOM_CYLINDER, [0.015 * s, 0.5 * s, 0], _world(coords, 0.5 * s), eye, (*_unit(POINT_COLOUR), 1.0), ""))
            out.append((mj.mjGEOM_SPHERE, [0.06 * s, 0, 0], _world(coords, s), eye, (*_unit(POINT_COLOUR), 1.0), name))
        for k, _, region in self.marks.regions:
            rgb = _unit(proposition_colour(k))
            for low, high, axis in _extents(region, self.marks.dim):
                lo = low if math.isfinite(low) else -reach
                hi = high if math.isfinite(high) else reach
                if hi <= lo:
                    continue
                half = np.full(3, reach)
                centre = np.zeros(3)
                half[axis], centre[axis] = (hi - lo) / 2, (hi + lo) / 2
                if self.marks.dim == 1:
                    half[1] = s  # a strip along the line the robot runs on
                half[2], centre[2] = 0.004 * s, 0.004 * s
                out.append((mj.mjGEOM_BOX, half, centre, eye, (*rgb, 0.3), ""))
                for bound in (low, high):
                    if math.isfinite(bound):
                        wall, at = half.copy(), centre.copy()
                        wall[axis], at[axis] = 0.005 * s, bound
                        wall[2], at[2] = 0.5 * s, 0.5 * s
                        out.append((mj.mjGEOM_BOX, wall, at, eye, (*rgb, 0.35), ""))
            if isinstance(region, Box) and self.marks.dim >= 2:
                out.extend(self._box_geoms(region, rgb, reach))
            if isinstance(region, Ball) and self.marks.dim >= 2:
                centre = _world(region.centre, 0.005 * s)
                out.append((mj.mjGEOM_CYLINDER, [region.radius, 0.005 * s, 0], centre, eye, (*rgb, 0.35), ""))
        return out

    def _box_geoms(self, box: Box, rgb: tuple[float, float, float], reach: float) -> list[tuple]:
        """A box region on the plane: its floor tinted, a low wall on each finite side (unbounded sides reach ``reach``)."""
        mj = self._mujoco.mjtGeom
        s = self._size
        eye = np.eye(3).ravel()
        lo = [b if math.isfinite(b) else -reach for b in box.low[:2]]
        hi = [b if math.isfinite(b) else reach for b in box.high[:2]]
        half = np.array([(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, 0.004 * s])
        centre = np.array([(hi[0] + lo[0]) / 2, (hi[1] + lo[1]) / 2, 0.004 * s])
        out = [(mj.mjGEOM_BOX, half, centre, eye, (*rgb, 0.3), "")]
        for axis in (0, 1):
            for bound in (box.low[axis], box.high[axis]):
                if math.isfinite(bound):
                    wall, at = half.copy(), centre.copy()
                    wall[axis], at[axis] = 0.005 * s, bound
                    wall[2], at[2] = 0.5 * s, 0.5 * s
                    out.append((mj.mjGEOM_BOX, wall, at, eye, (*rgb, 0.35), ""))
        return out

    def render(self) -> np.ndarray:
        """The current state as an ``(height, width, 3)`` uint8 frame."""
        mujoco = self._mujoco
        self.renderer.update_scene(self.data, self.camera)
        scene = self.renderer.scene
        for kind, size, pos, mat, rgba, label in self._geoms:
            if scene.ngeom >= scene.maxgeom:
                break  # max_geom leaves room for every mark; a model that fills it loses marks, not the frame
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, kind, np.asarray(size, dtype=np.float64), np.asarray(pos, dtype=np.float64),
                                np.asarray(mat, dtype=np.float64), np.asarray(rgba, dtype=np.float32))
            geom.segid = -1  # not an object of the model: segmentation renders it as background
            if label:
                geom.label = label
            scene.ngeom += 1
        return self.renderer.render()

    def close(self) -> None:
        """Frees the GL context."""
        self.renderer.close()


def _unit(rgb: tuple[int, int, int]) -> tuple[float, float, float]:
    return tuple(c / 255 for c in rgb)  # type: ignore[return-value]


def _extents(region: Region, dim: int) -> list[tuple[float, float, int]]:
    """``(low, high, axis)`` slabs of a region drawn as bounds on an axis: an interval, or a disc or box on a line."""
    if isinstance(region, Interval):
        return [(region.low, region.high, region.axis)]
    if isinstance(region, Box):
        return [(region.low[0], region.high[0], 0)] if dim == 1 else []  # on a plane: _box_geoms
    if dim == 1:
        c = region.centre[0]
        return [(c - region.radius, c + region.radius, 0)]
    return []


class PointMassView:
    """Frames of the point mass with the task's marks, drawn by the env itself and enlarged.

    The point mass draws small frames (400x100 on a line, 200x200 on a plane)
    so that tests can record them cheaply; for a video they are enlarged by
    a whole factor (nearest pixel) to about ``width`` pixels wide, so the
    overlay's text fits.
    """

    def __init__(self, base, marks: TaskMarks, width: int = 640) -> None:
        self.base = base
        base.show_task(marks.points, [(proposition_colour(k), region) for k, _, region in marks.regions])
        self._width = width
        self._factor: int | None = None

    def render(self) -> np.ndarray:
        frame = np.asarray(self.base.render())
        if self._factor is None:
            self._factor = max(1, round(self._width / frame.shape[1]))
        f = self._factor
        return frame if f == 1 else np.repeat(np.repeat(frame, f, axis=0), f, axis=1)

    def close(self) -> None:
        pass


class EnvView:
    """Frames of any other environment: its own ``render()``, with nothing drawn."""

    def __init__(self, env) -> None:
        self.env = env

    def render(self) -> np.ndarray:
        frame = self.env.render()
        if frame is None:
            raise RmdslError("the environment returned no frame (was it made with render_mode='rgb_array'?)")
        return np.asarray(frame)

    def close(self) -> None:
        pass


def task_view(env, width: int = 640, height: int = 352):
    """The view that draws ``env``'s task (see the module docstring).

    Args:
        env: A :class:`~rmdsl.envs.wrapper.RewardMachineEnv` (made with
            ``render_mode="rgb_array"`` for environments that draw themselves).
        width: Frame width (MuJoCo) or about the width (the point mass enlarged).
        height: Frame height (MuJoCo).
    """
    from rmdsl.envs.point_mass import PointMassEnv

    base = env.unwrapped
    marks = task_marks(env.task, env.adapter.position)
    if isinstance(base, PointMassEnv):
        return PointMassView(base, marks, width)
    if env.adapter.is_mujoco:
        return MujocoView(base, marks, width, height)
    return EnvView(env)

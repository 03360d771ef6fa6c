"""Declared quantities: what an environment exposes to task files, and where each value comes from.

Task files name environment quantities (``x``, a fingertip's ``tip_y``, ...)
in proposition predicates, and reward terms (``reward_ctrl``, ...) in rewards.
Every quantity is *declared*: a ``quantity`` statement says where its value is
read, ``position`` which quantities are the robot's position (what points,
``dist``, ``near`` and ``start`` are about), and ``term``/``cost`` which
``info`` keys are reward terms. The environments rmdsl knows are not a table
in code: they are domain files shipped in ``tasks/domains/*.domain``, read by
:func:`env_quantities` with the same declarations a task file may contain. A
task file declares what its environment lacks (or the whole set, for an
environment rmdsl knows nothing about), and its declarations travel with it.

Sources
-------
``quantity NAME = source else source ...``; the value is the first source's,
and a later one stands in only where an ``info`` key is missing:

* ``info["key"]``: the value the environment reports in the ``info`` of the
  step. Reset ``info`` often lacks keys (MuJoCo's envs report velocities only
  after a step): there the next source is used, or NaN where there is none
  (the labels at reset are reported but never move the machine). At a step a
  missing key is an error at the declaration, naming the keys ``info`` has.
* ``obs[i]``: element ``i`` of the environment's observation (before the
  machine state is appended).
* ``qpos[i]``, ``qvel[i]``: MuJoCo's generalised positions and velocities
  (``data.qpos``, ``data.qvel``) of the state the step reached.
* ``body["name"].f``, ``site["name"].f``: a MuJoCo body's frame origin
  (``data.xpos``) or a site (``data.site_xpos``), in world coordinates:
  ``f`` is ``x``, ``y`` or ``z`` for the position, ``vx``, ``vy`` or ``vz``
  for the velocity. Positions are of the state the step reached (rmdsl runs
  MuJoCo's forward kinematics for it: after ``mj_step``, ``data.xpos`` still
  holds the last substep's start). Velocities are finite differences over the
  environment step, ``(p_after - p_before) / dt`` with ``dt`` the env's step
  (``model.opt.timestep * frame_skip``), exactly as Gymnasium computes its
  ``x_velocity``; at reset, where there is no previous step, the
  instantaneous velocity (``mj_objectVelocity``, world frame).

Names of keys, bodies and sites and indices into the observation, ``qpos``
and ``qvel`` are checked when the environment is made (the compiler knows no
environment); a name the environment lacks is an error at ``file:line:col``
of the source, naming what the environment has.

Values computed by rmdsl (every source but ``info``) are written into the
step's ``info`` as ``rm_quantity_NAME`` (:attr:`Quantity.info_key`), so that
every labelling path, scalar and batched, reads all quantities from ``info``.

Start states
------------
``start q ~ ...`` places the robot so that ``q`` takes the drawn value. A
quantity can be placed when one of its sources is ``qpos[i]`` (that
coordinate is set), or a body's or site's ``x``/``y``/``z`` whose top-level
body (a child of the world) moves along that world axis by a free joint or a
slide joint before any rotation (its ``qpos`` coordinate is shifted by the
difference); the point mass places its position quantities itself.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from rmdsl.errors import SourceError, Span, did_you_mean
from rmdsl.resources import data_path
from rmdsl.syntax import ast, read_source
from rmdsl.syntax.parser import parse_domain_file

__all__ = [
    "COMPUTED_PREFIX",
    "EnvQuantities",
    "Quantity",
    "Source",
    "compile_declarations",
    "env_quantities",
    "load_domain",
    "shipped_domains",
]

#: Source kind -> what its bracket holds.
SOURCE_KINDS = {
    "info": "key",
    "obs": "index",
    "qpos": "index",
    "qvel": "index",
    "body": "name",
    "site": "name",
}
#: Fields of ``body[...]``/``site[...]``: positions and velocities along the world axes.
FIELDS = ("x", "y", "z", "vx", "vy", "vz")
#: Largest index accepted in ``obs[i]``, ``qpos[i]``, ``qvel[i]`` (the env checks its own size).
MAX_INDEX = 2**31 - 1
#: ``info`` key prefix of the quantities rmdsl computes (see the module docstring).
COMPUTED_PREFIX = "rm_quantity_"
#: Most coordinates a position may have.
MAX_POSITION_DIMS = 3
#: Settings of a ``domain`` block: name -> (kind, description).
DOMAIN_SETTINGS = {
    "terminates": ("bool", "whether the environment ends episodes by itself (besides its time limit)"),
    "termination_switch": ("str", "the setting that turns that end off, e.g. terminate_when_unhealthy"),
    "observation_columns": ("columns", "the observation columns of the position quantities when it keeps them"),
    "positions_observed_by_default": ("bool", "whether it keeps them without exclude_current_positions_from_observation"),
}


@dataclass(frozen=True)
class Source:
    """One place a quantity's value can be read (see the module docstring).

    Attributes:
        kind: ``info``, ``obs``, ``qpos``, ``qvel``, ``body`` or ``site``.
        key: The ``info`` key or the body's or site's name (``str``), or the
            index into the observation, ``qpos`` or ``qvel`` (``int``).
        field: For bodies and sites, one of :data:`FIELDS`; else ``None``.
        span: Where it is written (not part of equality).
    """

    kind: str
    key: str | int
    field: str | None = None
    span: Span | None = dataclasses.field(default=None, compare=False, repr=False)  # `field` is taken above

    @property
    def axis(self) -> int | None:
        """The world axis of a body's or site's field (0, 1, 2), else ``None``."""
        return None if self.field is None else "xyz".index(self.field[-1])

    @property
    def is_velocity(self) -> bool:
        """Whether it is a body's or site's velocity (``vx``, ``vy``, ``vz``)."""
        return self.field is not None and self.field.startswith("v")

    def __str__(self) -> str:
        key = f'"{self.key}"' if isinstance(self.key, str) else str(self.key)
        return f"{self.kind}[{key}]" + (f".{self.field}" if self.field else "")


@dataclass(frozen=True)
class Quantity:
    """A declared quantity: its name and where its value comes from.

    Attributes:
        name: The name predicates use.
        sources: The value is the first source's; a later one stands in where
            an ``info`` key is missing (only ``info`` sources can be followed).
        span: Where it is declared (not part of equality, like the two below).
        text: The text of the file it is declared in (for located errors).
        filename: That file's name.
        implicit: Not declared anywhere: on an environment without
            declarations, a name the task reads is the ``info`` key of that
            name (:func:`implicit_quantity`).
    """

    name: str
    sources: tuple[Source, ...]
    span: Span | None = field(default=None, compare=False, repr=False)
    text: str | None = field(default=None, compare=False, repr=False)
    filename: str | None = field(default=None, compare=False)
    implicit: bool = False

    @property
    def computed(self) -> bool:
        """Whether rmdsl computes it (its first source is not an ``info`` key)."""
        return self.sources[0].kind != "info"

    @property
    def info_key(self) -> str:
        """The ``info`` key its value is read from: the key of an ``info`` source, else ``rm_quantity_NAME``."""
        first = self.sources[0]
        return str(first.key) if first.kind == "info" else COMPUTED_PREFIX + self.name

    def error(self, message: str, source: Source | None = None, hint: str | None = None) -> SourceError:
        """A :class:`SourceError` located at ``source`` (default: the declaration), in the declaring file."""
        span = source.span if source is not None and source.span is not None else self.span
        return SourceError(message, text=self.text, filename=self.filename, span=span, hint=hint)

    def describe(self) -> str:
        """The declaration as written, e.g. ``x = info["x_position"] else qpos[0]``."""
        return f"{self.name} = " + " else ".join(str(s) for s in self.sources)


def implicit_quantity(name: str) -> Quantity:
    """The quantity a name stands for on an environment without declarations: the ``info`` key of that name."""
    return Quantity(name, (Source("info", name),), implicit=True)


@dataclass(frozen=True)
class EnvQuantities:
    """The quantities and reward terms one environment provides.

    Attributes:
        position: The position quantities, in coordinate order (``("x",)`` or
            ``("x", "y")``); ``dist``/``near``, points and starts use these.
        quantities: Quantity name -> its declaration.
        reward_terms: ``info`` keys usable as per-step reward terms.
        nonpositive_terms: Reward terms that are never positive (a cost such
            as ``reward_ctrl``; declared with ``cost``).
        terminates: Whether the environment ends episodes by itself (besides
            its time limit), with its default settings.
        termination_switch: The keyword argument that turns that off (e.g.
            ``terminate_when_unhealthy``), or ``None``.
        observation_columns: The columns of the observation that hold the
            position quantities (in :attr:`position` order) when the
            observation includes them; empty when unknown.
        positions_observed_by_default: Whether the observation includes the
            positions unless ``exclude_current_positions_from_observation``
            says otherwise (MuJoCo's envs leave them out by default).
        filename: The domain file it was read from (``None`` for a task's own).
    """

    position: tuple[str, ...]
    quantities: Mapping[str, Quantity]
    reward_terms: frozenset[str]
    nonpositive_terms: frozenset[str] = frozenset()
    terminates: bool = False
    termination_switch: str | None = None
    observation_columns: tuple[int, ...] = ()
    positions_observed_by_default: bool = False
    filename: str | None = field(default=None, compare=False)

    def position_columns(self, env_kwargs: dict) -> tuple[int, ...] | None:
        """The observation columns of the positions for an env made with ``env_kwargs``, or ``None`` when it has none."""
        if not self.observation_columns:
            return None
        excluded = env_kwargs.get("exclude_current_positions_from_observation", not self.positions_observed_by_default)
        return None if excluded else self.observation_columns

    def can_terminate(self, env_kwargs: dict) -> bool:
        """Whether the environment made with ``env_kwargs`` may end an episode by itself."""
        if not self.terminates:
            return False
        return self.termination_switch is None or bool(env_kwargs.get(self.termination_switch, True))

    @property
    def info_keys(self) -> dict[str, str]:
        """Quantity -> the ``info`` key its value is read from (:attr:`Quantity.info_key`)."""
        return {n: q.info_key for n, q in self.quantities.items()}


@dataclass(frozen=True)
class Declarations:
    """The ``quantity``, ``position``, ``term`` and ``cost`` statements of one file, checked.

    Attributes:
        quantities: Name -> declaration, in the file's order.
        position: The ``position`` statement's names, or ``None`` without one.
        terms: Every declared reward term (``term`` and ``cost``).
        costs: The ``cost`` terms.
        position_span: Where the ``position`` statement is.
    """

    quantities: dict[str, Quantity]
    position: tuple[str, ...] | None
    terms: frozenset[str]
    costs: frozenset[str]
    position_span: Span | None = None

    @property
    def empty(self) -> bool:
        """Whether the file declares nothing."""
        return not self.quantities and self.position is None and not self.terms


def compile_declarations(
    statements: Iterable[ast.Statement],
    *,
    text: str | None,
    filename: str | None,
    base: EnvQuantities | None = None,
    taken: Mapping[str, str] | None = None,
) -> Declarations:
    """Checks the declarations among ``statements`` (the others are ignored).

    Args:
        statements: A file's statements.
        text: The file's text (for located errors and in each :class:`Quantity`).
        filename: Its name.
        base: The environment's shipped declarations, which a task's extend:
            its quantities cannot be declared again, its position may be
            named by ``position``.
        taken: Names already given a meaning in the file (points, ...), name ->
            what they are.

    Raises:
        SourceError: A source of an unknown kind, a key of the wrong form, an
            unknown field, a source after one that is always there, a
            duplicate name or statement, a ``position`` naming an undeclared
            quantity.
    """
    base_quantities = base.quantities if base is not None else {}
    taken = dict(taken or {})

    def error(span: Span | None, msg: str, hint: str | None = None) -> SourceError:
        return SourceError(msg, text=text, filename=filename, span=span, hint=hint)

    quantities: dict[str, Quantity] = {}
    position: tuple[str, ...] | None = None
    position_span: Span | None = None
    terms: dict[str, Span | None] = {}
    costs: set[str] = set()
    statements = list(statements)
    for s in statements:
        if not isinstance(s, ast.QuantityStmt):
            continue
        if s.name in base_quantities:
            declared = base_quantities[s.name]
            where = f" ({declared.filename}:{declared.span.line})" if declared.filename and declared.span else ""
            raise error(s.span, f"{s.name!r} is already a quantity of this environment{where}",
                        "give the task's own quantity another name")
        if s.name in quantities:
            first = quantities[s.name].span
            raise error(s.span, f"duplicate quantity {s.name!r}" + (f" (the first is on line {first.line})" if first else ""))
        if s.name in taken:
            raise error(s.span, f"duplicate name {s.name!r}: already defined as a {taken[s.name]}")
        sources = tuple(_source(src, error) for src in s.sources)
        for before, after in zip(sources, sources[1:]):
            if before.kind != "info":
                raise error(after.span, f"this source is never used: {before} is always there",
                            "only an info key can be missing (at reset); put the info source first")
        quantities[s.name] = Quantity(s.name, sources, span=s.span, text=text, filename=filename)
    known = {**base_quantities, **quantities}
    for s in statements:
        if isinstance(s, ast.PositionStmt):
            if position is not None:
                raise error(s.span, f"duplicate 'position' statement (the first is on line {position_span.line})"
                            if position_span else "duplicate 'position' statement")
            names = []
            for name, span in s.names:
                if name not in known:
                    hint = did_you_mean(name, known) or (f"declared quantities: {', '.join(known)}" if known
                                                         else f"declare it first, e.g. `quantity {name} = obs[0]`")
                    raise error(span, f"{name!r} is not a declared quantity", hint)
                if name in names:
                    raise error(span, f"{name!r} is listed twice in 'position'")
                names.append(name)
            if len(names) > MAX_POSITION_DIMS:
                raise error(s.span, f"a position has at most {MAX_POSITION_DIMS} coordinates, not {len(names)}")
            position, position_span = tuple(names), s.span
        elif isinstance(s, ast.TermStmt):
            for name, span in s.names:
                if name in terms:
                    raise error(span, f"reward term {name!r} is declared twice")
                terms[name] = span
                if s.cost:
                    costs.add(name)
    return Declarations(quantities, position, frozenset(terms), frozenset(costs), position_span)


def _source(src: ast.SourceExpr, error) -> Source:
    """The checked :class:`Source` of a written one."""
    kind = src.kind
    if kind not in SOURCE_KINDS:
        raise error(src.span, f"unknown source {kind!r}",
                    did_you_mean(kind, SOURCE_KINDS) or
                    'sources: info["key"], obs[i], qpos[i], qvel[i], body["name"].x, site["name"].x')
    wants = SOURCE_KINDS[kind]
    if wants == "index":
        if src.quoted or not src.key.isdigit():
            raise error(src.span, f"{kind}[...] takes an index, a whole number >= 0, not {src.key!r}"
                        if src.quoted else f"{kind}[...] takes an index, a whole number >= 0, not {src.key}")
        key: str | int = int(src.key)
        if key > MAX_INDEX:
            raise error(src.span, f"index {src.key} is too large")
    else:
        if not src.quoted:
            raise error(src.span, f'{kind}[...] takes a {wants} in quotes, e.g. {kind}["{"x_position" if kind == "info" else "torso"}"]')
        if not src.key:
            raise error(src.span, f"{kind}[...] takes a non-empty {wants}")
        key = src.key
    if kind in ("body", "site"):
        if src.field is None:
            raise error(src.span, f'{kind}["{src.key}"] needs a field: one of {", ".join(FIELDS)}',
                        f'e.g. {kind}["{src.key}"].x')
        if src.field not in FIELDS:
            raise error(src.span, f"unknown field {src.field!r} of a {kind}",
                        did_you_mean(src.field, FIELDS) or f"fields: {', '.join(FIELDS)}")
    elif src.field is not None:
        raise error(src.span, f"{kind}[...] has no fields (.{src.field})")
    return Source(kind, key, src.field, span=src.span)


def extend(base: EnvQuantities | None, decls: Declarations) -> EnvQuantities | None:
    """``base`` with a task's declarations added (its ``position`` replaces the base's); ``None`` when both are empty.

    Without a base (an environment rmdsl does not know) and without a
    ``position`` statement, the position is ``("x", "y")`` when the task
    declares no quantities (then every name is an ``info`` key) and none
    otherwise.
    """
    if decls.empty:
        return base
    if base is None:
        position = decls.position if decls.position is not None else () if decls.quantities else ("x", "y")
        return EnvQuantities(position, dict(decls.quantities), decls.terms, decls.costs)
    return replace(
        base,
        position=decls.position if decls.position is not None else base.position,
        quantities={**base.quantities, **decls.quantities},
        reward_terms=base.reward_terms | decls.terms,
        nonpositive_terms=base.nonpositive_terms | decls.costs,
    )


# ------------------------------------------------------------------ domain files
def load_domain(path: str | Path) -> dict[str, EnvQuantities]:
    """Reads a domain file: environment id -> what it provides.

    A domain file holds one ``domain "Id", ... { setting = value, ... }``
    statement (the settings are :data:`DOMAIN_SETTINGS`), the ``quantity``
    declarations, one ``position`` statement and the ``term``/``cost`` reward
    terms.

    Raises:
        SourceError: Any problem in the file, located.
    """
    text = read_source(path)
    filename = str(path)
    tree = parse_domain_file(text, filename)

    def error(span: Span | None, msg: str, hint: str | None = None) -> SourceError:
        return SourceError(msg, text=text, filename=filename, span=span, hint=hint)

    domains = [s for s in tree.statements if isinstance(s, ast.DomainStmt)]
    if not domains:
        raise error(None, "a domain file needs a 'domain \"Id\"' statement")
    if len(domains) > 1:
        raise error(domains[1].span, f"duplicate 'domain' statement (the first is on line {domains[0].span.line})")
    stmt = domains[0]
    decls = compile_declarations(tree.statements, text=text, filename=filename)
    if decls.position is None:
        raise error(stmt.span, "a domain file needs a 'position' statement", "e.g. `position x, y`")
    settings: dict[str, object] = {}
    for arg in stmt.args:
        if arg.name not in DOMAIN_SETTINGS:
            raise error(arg.span, f"unknown domain setting {arg.name!r}",
                        did_you_mean(arg.name, DOMAIN_SETTINGS) or f"settings: {', '.join(DOMAIN_SETTINGS)}")
        if arg.name in settings:
            raise error(arg.span, f"duplicate domain setting {arg.name!r}")
        kind = DOMAIN_SETTINGS[arg.name][0]
        value = arg.value
        ok = (isinstance(value, bool) if kind == "bool" else isinstance(value, str) if kind == "str" else
              isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value))
        if not ok:
            want = {"bool": "true or false", "str": "a string", "columns": "a list of column indices"}[kind]
            raise error(arg.span, f"domain setting {arg.name} must be {want}, got {value!r}")
        settings[arg.name] = tuple(value) if kind == "columns" else value
    columns = settings.get("observation_columns", ())
    if columns and len(columns) != len(decls.position):
        raise error(stmt.span, f"observation_columns has {len(columns)} column(s) for a {len(decls.position)}D position")
    info = EnvQuantities(
        position=decls.position,
        quantities=decls.quantities,
        reward_terms=decls.terms,
        nonpositive_terms=decls.costs,
        terminates=bool(settings.get("terminates", False)),
        termination_switch=settings.get("termination_switch"),  # type: ignore[arg-type]
        observation_columns=columns,  # type: ignore[arg-type]
        positions_observed_by_default=bool(settings.get("positions_observed_by_default", False)),
        filename=filename,
    )
    return {env_id: info for env_id in stmt.env_ids}


@functools.cache
def shipped_domains() -> Mapping[str, EnvQuantities]:
    """Every environment id the shipped domain files (``tasks/domains/*.domain``) describe.

    Raises:
        SourceError: A shipped domain file is broken, or two describe one id.
    """
    out: dict[str, EnvQuantities] = {}
    origin: dict[str, str] = {}
    for path in sorted(data_path("tasks", "domains").glob("*.domain")):
        for env_id, info in load_domain(path).items():
            if env_id in out:
                raise SourceError(f"environment {env_id!r} is described twice (also in {origin[env_id]})", filename=str(path))
            out[env_id], origin[env_id] = info, str(path)
    return out


def env_quantities(env_id: str) -> EnvQuantities | None:
    """What ``env_id`` exposes (its shipped domain), or ``None`` for environments rmdsl does not know."""
    return shipped_domains().get(env_id)


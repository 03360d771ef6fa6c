"""Compiling task files: parse tree -> checked :class:`Task` with a minimal machine.

The :class:`Task` value itself lives in :mod:`rmdsl.compiler.task_data`
(re-exported here); the forms of a task, the rewards each pays and the reward
machine a spec means, in :mod:`rmdsl.compiler.task_forms`. This module is the
one pass from a checked parse tree to a task (scope, predicates, domain, spec
or machine block, rewards), each step feeding the next and locating its
errors in the file the same way.

A task file binds an environment, names points, defines propositions by
predicates over environment quantities, states domain constraints, and gives
either a temporal specification (``spec``) with rewards or an explicit machine
block.

Limits
------
Inputs within these limits compile in seconds or are refused with a located
error (exit 2), never a hang, a ``RecursionError`` or an internal error:

* the file: a regular file of at most 1 MiB (read bounded; FIFOs and devices
  refused), UTF-8, a leading byte-order mark ignored (:mod:`rmdsl.syntax.parser`);
* formulas and expressions nested at most 200 deep
  (:data:`rmdsl.syntax.parser.MAX_DEPTH`), a predicate's evaluation at most
  200 deep counting the propositions it uses
  (:data:`rmdsl.compiler.predicates.MAX_PREDICATE_DEPTH`);
* at most :data:`MAX_PROPOSITIONS` propositions and :data:`MAX_MACHINE_EDGES`
  machine edges; ``max_steps`` from 1 to :data:`MAX_STEPS`; numbers finite,
  integer env arguments within 64 bits;
* the spec's automaton within the construction's budget
  (:mod:`rmdsl.compiler.ltlf`: states, edges, BDD nodes), reported at the spec.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Reward, RewardMachine
from rmdsl.automaton.minimize import minimize
from rmdsl.automaton.tables import MAX_TABLE_PROPOSITIONS
from rmdsl.automaton.raw import Finding, RawEdge, RawMachine, lint, to_machine
from rmdsl.compiler.domain import derive_domain
from rmdsl.compiler.guards import guard_from_ast
from rmdsl.compiler.ltlf import compile_ltlf
from rmdsl.compiler.predicates import Predicate, Scope, compile_predicate, constant_value
from rmdsl.compiler.quantities import compile_declarations, env_quantities, extend
from rmdsl.compiler.task_data import Constraint, StartSpec, Task
from rmdsl.compiler.task_forms import REWARD_KINDS, forever_parts, goal_machine, loop_machine, task_form, unpaid_reward
from rmdsl.errors import InputLimitError, MachineError, SourceError, Span, did_you_mean
from rmdsl.syntax import ast, parse_task_file, read_source
from rmdsl.syntax.parser import RESERVED_NAMES, reserved_name_error

DEFAULT_MAX_STEPS = 1000
#: Most propositions a task may define. Tables of machines have 2**k columns
#: and stop at 20; beyond a few hundred, checking and printing guards gets slow.
MAX_PROPOSITIONS = 64
#: Largest time limit accepted (``max_steps``).
MAX_STEPS = 10**9
#: Most edges a machine block may have (real machines have tens).
MAX_MACHINE_EDGES = 10_000
START_DISTRIBUTIONS = {"uniform": 2, "fixed": 1}


class _Compiler:
    def __init__(self, tree: ast.TaskFile, strict: bool = True) -> None:
        self.strict = strict
        self.tree = tree
        self.text = tree.text
        self.filename = tree.filename
        self.findings: list[Finding] = []
        # Name -> what it names (point, proposition, quantity), kept as they are
        # defined, so checking a new name costs O(1) however long the file.
        self.taken: dict[str, str] = {}
        self.prop_spans: dict[str, Span | None] = {}

    def error(self, span: Span | None, msg: str, hint: str | None = None) -> SourceError:
        return SourceError(msg, text=self.text, filename=self.filename, span=span, hint=hint)

    def single(self, kind: type, what: str, required: bool = False):
        found = [s for s in self.tree.statements if isinstance(s, kind)]
        if len(found) > 1:
            first = found[0].span.line if found[0].span else "?"
            raise self.error(found[1].span, f"duplicate {what} statement (the first is on line {first})")
        if required and not found:
            raise self.error(None, f"missing {what} statement")
        return found[0] if found else None

    def compile(self) -> Task:
        task_stmt = self.single(ast.TaskStmt, "'task'", required=True)
        desc_stmt = self.single(ast.DescriptionStmt, "'description'")
        env_stmt = self.single(ast.EnvStmt, "'env'", required=True)
        max_stmt = self.single(ast.MaxStepsStmt, "'max_steps'")
        spec_stmt = self.single(ast.SpecStmt, "'spec'")
        machine_stmt = self.single(ast.MachineStmt, "'machine'")
        if spec_stmt is None and machine_stmt is None:
            raise self.error(None, "the task has neither a 'spec' nor a 'machine' block", "add e.g. `spec at_a then at_b`")
        if spec_stmt is not None and machine_stmt is not None:
            raise self.error(machine_stmt.span, "a task has either a 'spec' or a 'machine' block, not both")
        description = task_stmt.description or ""
        if desc_stmt is not None:
            if task_stmt.description:
                raise self.error(desc_stmt.span, "the description is already given in the 'task' statement")
            description = desc_stmt.text

        domain = env_quantities(env_stmt.env_id)
        decls = compile_declarations(self.tree.statements, text=self.text, filename=self.filename, base=domain)
        for name in decls.quantities:
            self.taken[name] = "quantity"
        env_info = extend(domain, decls)
        kwargs: dict = {}
        for arg in env_stmt.args:
            if arg.name in kwargs:
                raise self.error(arg.span, f"duplicate env argument {arg.name!r}")
            kwargs[arg.name] = arg.value
        max_steps = DEFAULT_MAX_STEPS
        if max_stmt is not None:
            steps = max_stmt.steps
            if not (1 <= steps <= MAX_STEPS) or steps != int(steps):
                got = f", not {_fmt_number(steps)}" if math.isfinite(steps) else ""
                raise self.error(max_stmt.span, f"max_steps must be a whole number from 1 to {MAX_STEPS:_}{got}")
            max_steps = int(steps)

        position = env_info.position if env_info else ("x", "y")
        # Names are checked against the declarations once there are any; on an environment
        # without a domain and a task that declares none, every name is an info key (None: open).
        quantities = frozenset(env_info.quantities) if domain is not None or decls.quantities else None
        self.terms = env_info.reward_terms if domain is not None or decls.terms else None
        self.known_env = domain is not None
        points = self.points(position)
        predicates = self.props(points, quantities, position)
        scope = Scope(points, quantities, position, predicates)
        start = self.start(points, position)
        constraints = self.constraints(predicates, scope)
        domain = Guard.all_of(c.guard for c in constraints)
        rewards = self.rewards(task_form(spec_stmt))
        order = tuple(predicates)
        raw_machine = None
        if spec_stmt is not None:
            try:
                machine = self.spec_machine(spec_stmt, order, domain, rewards, task_stmt.name)
            except InputLimitError as exc:
                raise self.error(
                    spec_stmt.span,
                    f"the spec is too complex to compile: {exc}",
                    "split the task, or declare which propositions exclude each other (exclusive/assume)",
                ) from None
            except MachineError as exc:  # e.g. a spec decided before its first step
                raise self.error(spec_stmt.span, str(exc)) from None
            used = _formula_props(spec_stmt.formula)
        else:
            raw_machine = self.explicit_machine(machine_stmt, order, domain, rewards, task_stmt.name)
            try:
                machine = minimize(to_machine(raw_machine, legacy_semantics=not self.strict))
            except MachineError as exc:  # pragma: no cover - lint() reports these first
                raise self.error(machine_stmt.span, str(exc)) from None
            used = set().union(*(e.guard.support for e in raw_machine.edges)) if raw_machine.edges else set()
        referenced: set[str] = set()
        for p in predicates.values():
            referenced |= _expr_names(p.expr)
        for name in predicates:
            if name not in used and name not in referenced:
                self.findings.append(
                    Finding(
                        "unused-proposition",
                        "warning",
                        f"proposition {name!r} is defined but never used",
                        self.prop_spans[name],
                    )
                )
        if len(order) > MAX_TABLE_PROPOSITIONS:
            # The compiler handles more, but environments and learners tabulate the machine: say so here,
            # where the culprit is, rather than when rmc env or rmc train refuses it.
            first = list(predicates)[MAX_TABLE_PROPOSITIONS]
            self.findings.append(Finding(
                "too-many-for-tables", "error",
                f"{len(order)} propositions: environments and learners tabulate a machine's 2**k valuations for "
                f"k <= {MAX_TABLE_PROPOSITIONS}, so this task cannot run (merge propositions or split the task)",
                self.prop_spans[first],
            ))
        env_end = rewards["env_end"].constant if "env_end" in rewards else 0.0
        trap = _early_end_trap(machine, env_info, kwargs, env_end)
        if trap is not None:
            self.findings.append(Finding("early-end-trap", "warning", trap, env_stmt.span))
        keys = env_info.info_keys if env_info else {}
        return Task(
            name=task_stmt.name,
            description=description,
            env_id=env_stmt.env_id,
            env_kwargs=kwargs,
            max_episode_steps=max_steps,
            start=start,
            points=points,
            predicates=predicates,
            machine=machine,
            raw_machine=raw_machine,
            constraints=constraints,
            quantity_keys=keys,
            env_info=env_info,
            findings=tuple(self.findings),
            source=self.text,
            filename=self.filename,
            env_end=env_end,
            declared_quantities=dict(decls.quantities),
            declared_terms=decls.terms,
        )

    # -- declarations ---------------------------------------------------
    def check_new_name(self, name: str, span: Span | None, taken: dict[str, str]) -> None:
        if name in taken:
            raise self.error(span, f"duplicate name {name!r}: already defined as a {taken[name]}")

    def points(self, position: tuple[str, ...]) -> dict[str, tuple[float, ...]]:
        points: dict[str, tuple[float, ...]] = {}
        for s in self.tree.statements:
            if isinstance(s, ast.PointStmt):
                self.check_new_name(s.name, s.span, self.taken)
                self.taken[s.name] = "point"
                if s.name in position:
                    raise self.error(s.span, f"{s.name!r} is a position quantity and cannot name a point")
                value = constant_value(s.value, points, text=self.text, filename=self.filename)
                if len(value) not in (1, len(position)):
                    raise self.error(
                        s.value.span,
                        f"type error: point {s.name} has {len(value)} coordinates; "
                        + (f"positions here are {len(position)}D ({', '.join(position)})" if position else
                           "this environment declares no position quantities, so points are numbers"),
                        None if position else "declare them, e.g. `position tip_x, tip_y`",
                    )
                points[s.name] = value
        return points

    def props(self, points, quantities, position) -> dict[str, Predicate]:
        predicates: dict[str, Predicate] = {}
        for q in quantities or ():
            self.taken.setdefault(q, "quantity")
        # One scope for all: it sees `predicates` grow, so each proposition can
        # use the earlier ones (and only those: the later are not there yet).
        scope = Scope(points, quantities, position, predicates)
        for s in self.tree.statements:
            if not isinstance(s, ast.PropStmt):
                continue
            self.check_new_name(s.name, s.span, self.taken)
            if s.name in RESERVED_NAMES:
                raise reserved_name_error(s.name, s.span, self.text, self.filename)
            if len(predicates) == MAX_PROPOSITIONS:
                raise self.error(
                    s.span,
                    f"too many propositions: a task may define at most {MAX_PROPOSITIONS}",
                    "machines over this many propositions are beyond what rmdsl can tabulate or check",
                )
            predicates[s.name] = compile_predicate(s.name, s.predicate, scope, text=self.text, filename=self.filename)
            self.taken[s.name] = "proposition"
            self.prop_spans[s.name] = s.span
        if not predicates:
            raise self.error(None, "the task defines no propositions", "add e.g. `prop at_b = x >= 2`")
        return predicates

    def start(self, points, position) -> tuple[StartSpec, ...]:
        out: list[StartSpec] = []
        seen: set[str] = set()
        for s in self.tree.statements:
            if not isinstance(s, ast.StartStmt):
                continue
            if s.quantity not in position:
                if not position:
                    raise self.error(s.span, f"cannot set the start of {s.quantity!r}: only position quantities can "
                                     "be set, and this environment declares none",
                                     f"declare them, e.g. `position {s.quantity}`")
                raise self.error(
                    s.span,
                    f"cannot set the start of {s.quantity!r}: only position quantities ({', '.join(position)}) can be set",
                )
            if s.quantity in seen:
                raise self.error(s.span, f"duplicate start for {s.quantity!r}")
            seen.add(s.quantity)
            if s.distribution not in START_DISTRIBUTIONS:
                raise self.error(
                    s.span, f"unknown start distribution {s.distribution!r}", f"available: {', '.join(START_DISTRIBUTIONS)}"
                )
            want = START_DISTRIBUTIONS[s.distribution]
            if len(s.args) != want:
                raise self.error(s.span, f"{s.distribution}() takes {want} argument(s), got {len(s.args)}")
            values = []
            for a in s.args:
                v = constant_value(a, points, text=self.text, filename=self.filename)
                if len(v) != 1:
                    raise self.error(a.span, "type error: a start bound must be a number (or a 1D point)")
                values.append(v[0])
            low, high = (values[0], values[0]) if len(values) == 1 else (values[0], values[1])
            if low > high:
                raise self.error(s.span, f"empty start range: {low} > {high}")
            if not math.isfinite(high - low):
                # A draw low + (high - low) * u would be inf or nan.
                raise self.error(s.span, f"start range {low}..{high} is too wide: its width is not a finite number")
            out.append(StartSpec(s.quantity, s.distribution, low, high))
        return tuple(out)

    def check_prop_ref(self, names: Iterable[str], span_of, predicates) -> None:
        for name in names:
            if name not in predicates:
                hint = did_you_mean(name, predicates) or f"defined propositions: {', '.join(predicates)}"
                raise self.error(span_of(name), f"undefined proposition {name!r}", hint)

    def guard_checker(self, predicates):
        def check(p: ast.Prop) -> None:
            self.check_prop_ref([p.name], lambda _: p.span, predicates)

        return check

    def constraints(self, predicates, scope: Scope) -> tuple[Constraint, ...]:
        out: list[Constraint] = []
        for s in self.tree.statements:
            if isinstance(s, ast.ExclusiveStmt):
                spans = dict(s.names)
                names = [n for n, _ in s.names]
                self.check_prop_ref(names, spans.get, predicates)
                seen: set[str] = set()
                for n, span in s.names:
                    if n in seen:
                        # at_most_one(a, a) would be !a: the proposition could never hold.
                        raise self.error(span, f"{n!r} is listed twice in 'exclusive'")
                    seen.add(n)
                out.append(Constraint("declared", f"exclusive {', '.join(names)}", Guard.at_most_one(names)))
            elif isinstance(s, ast.AssumeStmt):
                g = guard_from_ast(s.formula, self.guard_checker(predicates), text=self.text, filename=self.filename)
                out.append(Constraint("declared", f"assume {g.to_formula(order=tuple(predicates))}", g))
        declared = Guard.all_of(c.guard for c in out)
        for fact in derive_domain(predicates, scope):
            if fact.never is not None:
                # A predicate that is always false is a mistake in the file,
                # best shown at its definition (`rmc check`). Folding it into
                # the domain would instead make every spec that needs it
                # "decided before the first step", far from the culprit; left
                # out, the labeller simply never sets it.
                self.findings.append(
                    Finding("never-holds", "warning", f"proposition {fact.description}", self.prop_spans[fact.never])
                )
                continue
            if declared.implies(fact.guard):
                continue
            out.append(Constraint("derived", fact.description, fact.guard))
        domain = Guard.all_of(c.guard for c in out)
        if domain.is_false():
            raise self.error(None, "the domain constraints exclude every valuation")
        return tuple(out)

    def rewards(self, form: str) -> dict[str, Reward]:
        rewards: dict[str, Reward] = {}
        allowed = REWARD_KINDS[form]
        for s in self.tree.statements:
            if isinstance(s, ast.RewardStmt):
                if s.kind in rewards:
                    raise self.error(s.span, f"duplicate 'reward {s.kind}' statement")
                if s.kind not in allowed:
                    raise self.error(s.span, *unpaid_reward(s.kind, form))
                rewards[s.kind] = self.reward(s.reward)
                if s.kind == "env_end" and rewards[s.kind].terms:
                    raise self.error(
                        s.reward.span,
                        "'reward env_end' is a constant: it is paid on top of the step's own reward, "
                        "which already carries the env terms",
                        "e.g. reward env_end -100",
                    )
        step = rewards.get("step", Reward())
        rewards.setdefault("step", step)
        rewards.setdefault("fail", step)
        rewards.setdefault("complete", Reward.of(1.0))
        rewards.setdefault("cycle", Reward.of(1.0))
        return rewards

    def reward(self, r: ast.RewardExpr) -> Reward:
        # Literals are finite (the parser checks); their sum may still overflow.
        if not math.isfinite(r.constant):
            raise self.error(r.span, "the reward's constant is not a finite number")
        coefficients: dict[str, float] = {}
        for name, k, span in r.terms:
            coefficients[name] = coefficients.get(name, 0.0) + k
            if not math.isfinite(coefficients[name]):
                raise self.error(span, f"the coefficient of {name!r} is not a finite number")
        for name, _, span in r.terms:
            if self.terms is not None and name not in self.terms:
                declare = "" if self.known_env else f"declare it: `term {name}` (or `cost {name}`)"
                available = f"available: {', '.join(sorted(self.terms))}" if self.terms else ""
                raise self.error(
                    span,
                    f"unknown reward term {name!r} for this environment",
                    did_you_mean(name, self.terms) or "; ".join(x for x in (available, declare) if x) or None,
                )
        return Reward.of(r.constant, [(n, k) for n, k, _ in r.terms])

    # -- machines -------------------------------------------------------
    def spec_machine(self, stmt: ast.SpecStmt, order, domain: Guard, rewards, name: str) -> RewardMachine:
        formula = stmt.formula
        props = ast.prop_nodes(formula)
        predicates = {p: None for p in order}
        for p in props:
            self.check_prop_ref([p.name], lambda _, p=p: p.span, predicates)
        compile_args = dict(domain=domain, text=self.text, filename=self.filename)
        parts = forever_parts(formula)
        if parts is None:
            machine = goal_machine(compile_ltlf(formula, list(order), **compile_args), rewards)
        else:
            prefix, body = parts
            loop = compile_ltlf(body, list(order), **compile_args)
            first = compile_ltlf(prefix, list(order), **compile_args) if prefix is not None else None
            machine = loop_machine(first, loop, rewards)
        return minimize(machine.with_changes(name=name))

    def explicit_machine(self, stmt: ast.MachineStmt, order, domain: Guard, rewards, name: str) -> RawMachine:
        predicates = {p: None for p in order}
        initial = [i for i in stmt.items if isinstance(i, ast.MachineInitial)]
        if len(initial) != 1:
            raise self.error(stmt.span, "a machine block needs exactly one 'initial' state" + (f" (found {len(initial)})" if initial else ""))
        terminal: set[str] = set()
        for t in (i for i in stmt.items if isinstance(i, ast.MachineTerminal)):
            if initial[0].state in t.states:
                raise self.error(
                    t.span,
                    f"the initial state {initial[0].state} is terminal: the machine would end before its first step",
                )
            terminal |= set(t.states)
        states: dict[str, None] = {initial[0].state: None}
        edges_ast = [i for i in stmt.items if isinstance(i, ast.MachineEdge)]
        for e in edges_ast:
            states.setdefault(e.source, None)
            states.setdefault(e.target, None)
        for t in sorted(terminal):
            states.setdefault(t, None)
        if len(edges_ast) > MAX_MACHINE_EDGES:
            raise self.error(
                edges_ast[MAX_MACHINE_EDGES].span,
                f"too many edges: a machine block may have at most {MAX_MACHINE_EDGES}",
            )
        check = self.guard_checker(predicates)
        guards: dict[int, Guard] = {}
        written: dict[str, list[Guard]] = {}  # per source: the guards written out
        else_edge: dict[str, ast.MachineEdge] = {}
        for i, e in enumerate(edges_ast):
            if e.guard is not None:
                guards[i] = guard_from_ast(e.guard, check, text=self.text, filename=self.filename)
                written.setdefault(e.source, []).append(guards[i])
            elif e.source in else_edge:
                raise self.error(e.span, f"state {e.source} has more than one 'else' edge")
            else:
                else_edge[e.source] = e
        raw_edges: list[RawEdge] = []
        for i, e in enumerate(edges_ast):
            if e.guard is None:
                g = ~Guard.any_of(written.get(e.source, []))
            else:
                g = guards[i]
            reward = self.reward(e.reward) if e.reward is not None else rewards["step"]
            raw_edges.append(RawEdge(e.source, e.target, g, reward, e.span))
        raw = RawMachine(
            states=tuple(states),
            initial=initial[0].state,
            terminal=frozenset(terminal),
            edges=tuple(raw_edges),
            propositions=tuple(order),
            domain=domain,
            name=name,
        )
        findings = lint(raw)
        errors = [f for f in findings if f.severity == "error"]
        if errors and self.strict:
            first = errors[0]
            more = f" (and {len(errors) - 1} more problem(s); run `rmc check`)" if len(errors) > 1 else ""
            raise self.error(first.span, first.message + more)
        self.findings.extend(findings)
        return raw

    #: The reward terms names may use (``None``: any, on an environment that declares none).
    terms: frozenset[str] | None = None
    known_env = False


def _early_end_trap(machine: RewardMachine, env_info, env_kwargs: dict, env_end: float) -> str | None:
    """Why ending the episode early beats every policy that completes nothing, or ``None``.

    That is so when the environment may end episodes by itself, that end
    costs nothing (``reward env_end`` >= 0), and every reward a policy that
    completes nothing collects can only be <= 0: every edge whose constant
    is <= 0 has only terms that are never positive. An agent then learns to
    end its episodes (the Ant learns to fall) before it finds a completion.
    """
    if env_info is None or not env_info.can_terminate(env_kwargs) or env_end < 0:
        return None
    for e in machine.edges:
        if e.reward.constant > 0:
            continue  # a completion: not what a policy that completes nothing collects
        if any(k > 0 and name not in env_info.nonpositive_terms or k < 0 for name, k in e.reward.terms):
            return None
    switch = env_info.termination_switch
    turn_off = f"set {switch} = false in the env block, or " if switch else ""
    return ("ending the episode early beats every policy that completes nothing: the environment may end "
            "episodes by itself, that pays nothing, and every other step reward is <= 0 "
            f"({turn_off}price the end with `reward env_end R`, R < 0)")


def _fmt_number(x: float) -> str:
    text = repr(x)
    return text if len(text) <= 24 else f"{text[:20]}..."


def _formula_props(f: ast.Formula) -> set[str]:
    return {p.name for p in ast.prop_nodes(f)}


def _expr_names(e: ast.Expr) -> set[str]:
    out: set[str] = set()
    stack = [e]
    while stack:
        x = stack.pop()
        if isinstance(x, ast.Name):
            out.add(x.name)
        for attr in ("arg", "left", "right"):
            child = getattr(x, attr, None)
            if isinstance(child, ast.Expr):
                stack.append(child)
        for attr in ("args", "operands", "items"):
            stack.extend(getattr(x, attr, ()))
    return out


def compile_task(tree: ast.TaskFile, strict: bool = True) -> Task:
    """Compiles a parsed task file.

    Args:
        tree: The parsed file.
        strict: Refuse explicit machines that are nondeterministic or
            incomplete. With ``strict=False`` (used by ``rmc check``) those
            problems become findings and the machine follows the legacy
            semantics (first matching edge wins, gaps fall off to a terminal
            state).

    Raises:
        SourceError: Any problem in the file, located at ``file:line:col``.
    """
    compiler = _Compiler(tree, strict)
    try:
        return compiler.compile()
    except MachineError as exc:
        raise SourceError(str(exc), text=tree.text, filename=tree.filename) from None


def parse_and_compile(text: str, filename: str | None = None, strict: bool = True) -> Task:
    """Parses and compiles task-file text (see :func:`compile_task`)."""
    return compile_task(parse_task_file(text, filename), strict)


def load_task(path: str | Path, strict: bool = True) -> Task:
    """Reads, parses and compiles a task file (see :func:`compile_task`).

    Raises:
        SourceError: Problems in the file (with ``file:line:col``).
        InputLimitError: The file is too large.
    """
    return parse_and_compile(read_source(path), str(path), strict)

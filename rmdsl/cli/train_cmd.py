"""``rmc train``: train an agent on a task (CRM, HRM or a cross-product baseline)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from rmdsl.cli import EXIT_INTERRUPTED
from rmdsl.cli.argtypes import nonempty
from rmdsl.errors import RmdslError


def register(sub) -> None:
    """Adds the ``train`` subcommand."""
    from rmdsl.runs.config import ALGOS, BACKENDS, METHODS

    p = sub.add_parser(
        "train",
        help="train an agent on a task",
        description=(
            "Train with CRM, HRM or the cross-product baseline. Settings come from the study's defaults, "
            "then --config YAML, then the flags below, then --set key=value (repeatable). "
            "--resume RUN continues a killed run from its last checkpoint."
        ),
    )
    p.add_argument("task", nargs="?", type=nonempty, help="task file (.rm) or registered id (e.g. rmdsl/Ant-Task3-v0)")
    p.add_argument("--algo", choices=ALGOS,
                   help="learning algorithm (default: sac; ddpg option policies for hrm; dqn on discrete actions)")
    p.add_argument("--backend", choices=BACKENDS,
                   help="sb3: stable-baselines3/sb3-contrib on torch (default); sbx: the same learners on JAX "
                        "(sac, td3, ddpg, tqc, crossq; needs pip install \"rmdsl[jax]\")")
    p.add_argument("--method", choices=METHODS, help="how the machine is exploited (default: crm)")
    p.add_argument("--steps", help="environment steps, e.g. 3e6 (default: 3000000)")
    p.add_argument("--seed", help="random seed, 0 to 2147483647 (default: 0)")
    p.add_argument("--shaping", nargs="?", const="machine", choices=("machine", "geometry"), default=None,
                   help="add automated reward shaping; its potential: machine (default: value iteration over the "
                        "machine) or geometry (also the distance to the next goal's region)")
    p.add_argument("--env-id", help="run the task on another environment (e.g. rmdsl/PointMass1D-v0)")
    p.add_argument("--init-from-skills", type=nonempty, metavar="RUN",
                   help="seed the run from the skill run RUN (rmc skills): its episodes composed by the task's "
                        "machine fill the replay buffer and the actor is cloned on them (crm with sac, td3, ddpg "
                        "or tqc; config keys init_from_skills, init_episodes, init_bc_steps, init_critic_steps, "
                        "init_bc_keep_steps)")
    p.add_argument("--out", type=nonempty, help="run directory (default: runs/TASK-METHOD-SEED, with rmc sweep's task and "
                   "method labels; -seeded after the method for a run seeded from skills)")
    p.add_argument("--preset", type=nonempty, help="a shipped recipe applied before --config, flags and --set (see --list-presets)")
    p.add_argument("--list-presets", action="store_true", help="list the shipped presets: what each reproduces, its settings")
    p.add_argument("--config", type=nonempty, help="YAML file of settings")
    p.add_argument("--resume", type=nonempty, metavar="RUN", help="continue the run in RUN from its last checkpoint")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override any config key")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--stop-when-solved", action=argparse.BooleanOptionalAction, default=None,
                   help="end training at the first evaluation that meets the solved criterion (every episode >= 3 "
                        "cycles of a repeating task, >= 80%% of episodes succeed on a terminating one); with --resume, "
                        "--no-stop-when-solved trains a run that stopped there on to its budget")
    p.add_argument("--keep-models", action=argparse.BooleanOptionalAction, default=None,
                   help="keep every checkpoint's model under RUN/models/ (rmc eval --step N); with --resume, from "
                        "the checkpoint it resumes from on")
    p.set_defaults(run=run)


def _parse_steps(text: str) -> int:
    """``--steps`` by the rule of ``total_steps``, so ``3e6`` means the same here as in a config file."""
    from rmdsl.runs.config import coerce

    return coerce("total_steps", text, label="--steps")


def check_out_dir(path: Path, flag: str = "--out") -> None:
    """Fails unless ``path`` is, or can become, a run directory.

    Raises:
        RmdslError: ``path`` (or a folder above it) is a file, or its
            nearest existing folder is not writable.
    """
    if path.exists() and not path.is_dir():
        raise RmdslError(f"{flag} {path} is a file, not a run directory; pick another {flag}")
    parent = path
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise RmdslError(f"{flag} {path}: {parent} is a file, so no directory can be made below it")
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise RmdslError(f"{flag} {path}: cannot create or write in {parent} (permission denied)")


def default_out(config) -> Path:
    """``runs/<task label>-<method label>-<seed>``, e.g. ``runs/half_cheetah_task1-sbx-sac-crm-shaping-0``.

    The labels are :mod:`rmdsl.runs.names`', the names sweeps and
    reports give the same runs, so the task is named alike whether it was
    given as a file or as its registered id, and an ``env_id`` override or
    the JAX backend gets a folder of its own.
    """
    from rmdsl.runs.names import run_method_label, task_label

    return Path("runs") / f"{task_label(config.task, config.env_id)}-{run_method_label(config)}-{config.seed}"


#: The learner a run gets on discrete actions when no layer names one (the derived default cannot act there).
DISCRETE_DEFAULT_ALGO = "dqn"


def default_algo_for_actions(run):
    """``run`` (its config not yet validated) with a validated config: DQN instead of the derived default on discrete actions.

    ``make_config`` derives ``algo`` without the environment (``sac``; ``ddpg``
    for HRM): both need continuous actions. For a run whose algorithm no
    layer names, on an environment with discrete actions, the run gets
    :data:`DISCRETE_DEFAULT_ALGO` when it fits the method and the other
    settings (said on stderr); otherwise the derived default is validated,
    and the learner's check names what fits. The choice comes before
    validation, so that DQN's own settings (``exploration_fraction``) are not
    refused as settings SAC would ignore; the task is compiled once. Only
    ``rmc train`` does this: the Python API's ``make_config`` derives its
    default without an environment.

    Raises:
        RmdslError: The config breaks a rule between keys.
    """
    from dataclasses import replace

    import gymnasium

    from rmdsl.learners.factory import fitting_algos

    env = run.make_env()
    try:
        space = env.action_space
    finally:
        env.close()
    derived = run.config
    if isinstance(space, gymnasium.spaces.Discrete):
        try:
            config = replace(derived, algo=DISCRETE_DEFAULT_ALGO).validate()
        except RmdslError:
            # Another setting rules DQN out (a backend, init_from_skills): the derived default's check says what fits.
            config = None
        if config is not None and DISCRETE_DEFAULT_ALGO in fitting_algos(config, space):
            print(f"rmc train: {run.env_id or run.task.env_id} has discrete actions ({space}): {DISCRETE_DEFAULT_ALGO} "
                  f"instead of {derived.algo} (--algo picks another)", file=sys.stderr)
            return replace(run, config=config)
    return replace(run, config=derived.validate())


def coerce_key(key: str, value):
    """One preset setting, checked like a config-file entry."""
    from rmdsl.runs.config import check_key, coerce

    check_key(key)
    return coerce(key, value)


def list_presets_text() -> int:
    """Prints every shipped preset: name, what it reproduces, departures and settings."""
    from rmdsl.runs.presets import list_presets

    for i, preset in enumerate(list_presets()):
        if i:
            print()
        print(f"{preset.name}: {preset.reproduces}")
        print(f"  file: {preset.path}")
        for key, value in preset.settings.items():
            print(f"  {key} = {value}")
        for d in preset.departures:
            print(f"  departs: {d}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.list_presets:  # presets are YAML: no rl extra needed
        return list_presets_text()
    from rmdsl.learners.training import train
    from rmdsl.runs.config import load_yaml, make_config, parse_set

    if args.resume:
        given = [name for name, value in (
            ("a task", args.task), ("--preset", args.preset), ("--config", args.config), ("--out", args.out),
            ("--algo", args.algo), ("--backend", args.backend), ("--method", args.method), ("--shaping", args.shaping),
            ("--env-id", args.env_id), ("--init-from-skills", args.init_from_skills),
            ("--seed", args.seed), ("--set", args.set),
        ) if value]
        if given:
            # Never silently mixed settings: a resumed run keeps the ones it was started with.
            raise RmdslError(
                f"--resume continues {args.resume} with its stored settings; {', '.join(given)} cannot change them "
                "(only --steps, to train longer, --no-progress, --[no-]stop-when-solved and --[no-]keep-models apply); start a new run "
                "with --out instead"
            )
    layers: list[dict] = []
    if args.preset:
        from rmdsl.runs.presets import load_preset

        preset = load_preset(args.preset)
        try:
            layers.append({k: coerce_key(k, v) for k, v in preset.settings.items()})
        except RmdslError as exc:  # a broken shipped file: say which
            raise RmdslError(f"preset {preset.name} ({preset.path}): {exc}") from None
    if args.config:
        layers.append(load_yaml(args.config))
    flags: dict = {}
    if args.task:
        flags["task"] = args.task
    for key in ("algo", "backend", "method", "env_id", "init_from_skills"):
        value = getattr(args, key)
        if value is not None:
            flags[key] = value
    if args.shaping is not None:
        flags.update(shaping=True, shaping_potential=args.shaping)
    if args.seed is not None:
        from rmdsl.runs.config import coerce

        flags["seed"] = coerce("seed", args.seed, label="--seed")
    if args.steps is not None:
        flags["total_steps"] = _parse_steps(args.steps)
    if args.no_progress or not sys.stderr.isatty():
        flags["progress"] = False
    if args.stop_when_solved is not None:
        flags["stop_when_solved"] = args.stop_when_solved
    if args.keep_models is not None:
        flags["keep_models"] = args.keep_models
    layers.append(flags)
    layers.append(parse_set(args.set))
    from rmdsl.learners.resolved_run import ResolvedRun

    if args.resume:
        out = Path(args.resume)
        run = ResolvedRun.stored(out, total_steps=flags.get("total_steps"), progress=flags.get("progress"),
                                 stop_when_solved=flags.get("stop_when_solved"), keep_models=flags.get("keep_models"))
        config = run.config
    else:
        if any("algo" in layer for layer in layers):
            run = ResolvedRun.resolve(make_config(*layers))
        else:
            run = default_algo_for_actions(ResolvedRun.resolve(make_config(*layers, validate=False)))
        config = run.config
        out = Path(args.out) if args.out else default_out(config)
        check_out_dir(out)
        if config.learning_starts is not None and config.learning_starts >= config.total_steps:
            print(f"rmc train: warning: learning_starts ({config.learning_starts}) >= total_steps "
                  f"({config.total_steps}): the run collects experience but never trains", file=sys.stderr)
    shaping = f" + {config.shaping_potential} shaping" if config.shaping else ""
    print(f"rmc train: {config.algo}-{config.method}{shaping}"
          f"{'' if config.backend == 'sb3' else f' ({config.backend})'} on {config.task}, "
          f"{config.total_steps} steps, seed {config.seed} -> {out}", file=sys.stderr)
    try:
        result = train(run, out, resume=bool(args.resume))
    except ValueError as exc:
        if "found invalid values" not in str(exc):
            raise
        # torch's distributions refuse NaN parameters: the networks diverged.
        # The settings were valid one by one; together they were not.
        raise RmdslError(
            f"training diverged: the policy's outputs became NaN (learning_rate {config.learning_rate:g}, "
            f"gamma {config.gamma:g}); start a new run with a lower learning_rate (its checkpoints may "
            f"already hold NaN weights)"
        ) from None
    if result.interrupted:
        state = "interrupted; checkpoint saved"
    elif result.solved_at is not None:
        state = "solved, so stopped (stop_when_solved): done"
    else:
        state = "done"
    print(f"rmc train: {state} at step {result.steps} ({result.episodes} episodes); run in {result.run_dir}", file=sys.stderr)
    if result.interrupted:
        print(f"  resume with: rmc train --resume {result.run_dir}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0

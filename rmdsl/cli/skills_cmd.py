"""``rmc skills``: train one goal-conditioned skill for a domain (for ``rmc solve``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rmdsl.cli import EXIT_INTERRUPTED
from rmdsl.cli.argtypes import nonempty
from rmdsl.errors import RmdslError


def register(sub) -> None:
    """Adds the ``skills`` subcommand."""
    from rmdsl.compiler.skill_domains import SKILL_DOMAINS

    p = sub.add_parser(
        "skills",
        help="train a goal-conditioned skill for a domain",
        description=(
            "Train one policy that reaches any goal position of a domain (SAC with hindsight relabelling), "
            "for rmc solve to compose into any task of that domain without further training. "
            f"Domains: {', '.join(SKILL_DOMAINS)}. --resume RUN continues a stopped run."
        ),
    )
    p.add_argument("domain", nargs="?", type=nonempty, help=f"the domain: {', '.join(SKILL_DOMAINS)}")
    p.add_argument("--steps", help="environment steps, e.g. 3e5 (default: 100000)")
    p.add_argument("--seed", help="random seed (default: 0)")
    p.add_argument("--out", type=nonempty, help="run directory (default: runs/skills-DOMAIN-SEED)")
    p.add_argument("--resume", type=nonempty, metavar="RUN", help="continue the skill run in RUN from its last checkpoint")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a skill setting")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--keep-models", action=argparse.BooleanOptionalAction, default=None,
                   help="keep every checkpoint's model under RUN/models/ (rmc solve --step N); with --resume, from "
                        "the checkpoint it resumes from on")
    p.set_defaults(run=run)


def _parse_set(items: list[str]) -> dict:
    """``["key=value", ...]`` as YAML scalars (checked by the skill settings' rules afterwards)."""
    from rmdsl.runs.rules import parse_scalar, shown

    out = {}
    for item in items:
        if "=" not in item:
            raise RmdslError(f"--set expects key=value, got {shown(item)}")
        key, text = item.split("=", 1)
        out[key.strip()] = parse_scalar(text)
    return out


def run(args: argparse.Namespace) -> int:
    from rmdsl.cli.train_cmd import check_out_dir
    from rmdsl.learners.skills import train_skill
    from rmdsl.runs.skill_config import make_skill_config

    progress = False if (args.no_progress or not sys.stderr.isatty()) else None
    flags: dict = {}
    if args.steps is not None:
        flags["total_steps"] = args.steps
    if args.resume:
        given = [name for name, value in (("a domain", args.domain), ("--seed", args.seed), ("--out", args.out),
                                          ("--set", args.set)) if value]
        if given:
            raise RmdslError(f"--resume continues {args.resume} with its stored settings; {', '.join(given)} cannot "
                             "change them (only --steps, --no-progress and --[no-]keep-models apply)")
        out = Path(args.resume)
        steps = make_skill_config({"skill": "point1d", **flags}).total_steps if flags else None
        print(f"rmc skills: resuming {out}", file=sys.stderr)
        result = train_skill(None, out, resume=True, total_steps=steps, progress=progress, keep_models=args.keep_models)
    else:
        if not args.domain:
            raise RmdslError("name a domain (rmc skills DOMAIN) or --resume RUN")
        if args.keep_models is not None:
            flags["keep_models"] = args.keep_models
        layers = [{"skill": args.domain}, flags, _parse_set(args.set)]
        if args.seed is not None:
            layers.insert(2, {"seed": args.seed})
        if progress is False:
            layers.append({"progress": False})
        config = make_skill_config(*layers)
        out = Path(args.out) if args.out else Path("runs") / f"skills-{config.skill}-{config.seed}"
        check_out_dir(out)
        print(f"rmc skills: sac + hindsight relabelling on {config.skill}, {config.total_steps} steps, "
              f"seed {config.seed} -> {out}", file=sys.stderr)
        result = train_skill(config, out)
    state = "interrupted; checkpoint saved" if result.interrupted else "done"
    print(f"rmc skills: {state} at step {result.steps} ({result.episodes} episodes); run in {result.run_dir}", file=sys.stderr)
    if result.interrupted:
        print(f"  resume with: rmc skills --resume {result.run_dir}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0

"""The syntax layer: grammar loading, parsing into the AST, printing."""

from rmdsl.syntax.parser import parse_domain_file, parse_formula, parse_guard, parse_task_file, read_source
from rmdsl.syntax.printer import to_text

__all__ = ["parse_domain_file", "parse_formula", "parse_guard", "parse_task_file", "read_source", "to_text"]

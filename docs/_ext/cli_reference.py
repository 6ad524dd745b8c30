"""The ``cli-reference`` directive: every subcommand's ``--help``, taken from the argparse parsers.

``switch_casadi.cli.build_parser()`` holds every subcommand, whichever module registers it, so the
reference is always the parsers' own text: one section per command with its help as printed.
"""

from __future__ import annotations

import argparse
import importlib
import os
from typing import ClassVar

from docutils import nodes
from docutils.parsers.rst import Directive, directives

WIDTH = "88"   # columns argparse wraps the help to (the width of the page's text)


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """{name: parser} of the parser's subcommands, in the order they were registered."""
    for action in parser._actions:   # argparse keeps its subparsers here and nowhere public
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def help_text(parser: argparse.ArgumentParser) -> str:
    previous = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH
    try:
        return parser.format_help()
    finally:
        if previous is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = previous


class CliReference(Directive):
    required_arguments = 1          # module:function that returns the top-level parser
    option_spec: ClassVar[dict] = {"prog": directives.unchanged}

    def run(self):
        module, _, function = self.arguments[0].partition(":")
        parser = getattr(importlib.import_module(module), function)()
        prog = self.options.get("prog", parser.prog)
        out = [nodes.literal_block(text=help_text(parser), language="text")]
        for name, sub in subcommands(parser).items():
            section = nodes.section(ids=[nodes.make_id(f"{prog} {name}")])
            section += nodes.title(text=f"{prog} {name}")
            section += nodes.literal_block(text=help_text(sub), language="text")
            out.append(section)
        return out


def setup(app):
    app.add_directive("cli-reference", CliReference)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

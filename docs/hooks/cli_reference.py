"""MkDocs hook: the command-line reference page from the parsers themselves.

A page that holds the line ``<!-- cli-reference -->`` gets, in its place, the
``--help`` of every subcommand of ``profilometry`` (and of each sub-subcommand),
built by :func:`profilometry.app.cli.build_parser` exactly as the console script
builds them, so the reference cannot drift from the options.
"""

from __future__ import annotations

import argparse
import os

from profilometry.app.cli import COMMANDS, build_parser

MARKER = "<!-- cli-reference -->"


def _help(parser: argparse.ArgumentParser) -> str:
    os.environ["COLUMNS"] = "100"  # argparse wraps at the terminal's width: fixed, so the page is the same everywhere
    return parser.format_help().rstrip()


def _subparsers(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser]]:
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            out.extend(action.choices.items())
    return out


def reference() -> str:
    """Markdown: one section per command, its help in a code block, then its sub-commands'."""
    parts = []
    for name, _module, text in COMMANDS:
        parser, module = build_parser(name)
        parts.append(f"## `profilometry {name}`\n\n{text}.\n\n```text\n{_help(parser)}\n```\n")
        if module is None:
            parts.append("*(an optional part of the package that is not installed here)*\n")
        for sub, subparser in _subparsers(parser):
            parts.append(f"### `profilometry {name} {sub}`\n\n```text\n{_help(subparser)}\n```\n")
    return "\n".join(parts)


def on_page_markdown(markdown: str, **kwargs) -> str:  # noqa: ARG001 - MkDocs hook signature
    if MARKER in markdown:
        return markdown.replace(MARKER, reference())
    return markdown

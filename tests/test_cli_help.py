"""Every command's --help shows each option's default in one format, "(default: X)"."""

from __future__ import annotations

import argparse

import pytest

from cli import data, eval, repro, train, viz


def _commands(parser: argparse.ArgumentParser, path: str):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, f"{path} {name}")


ALL = [c for m, name in ((data, "rwmu-data"), (train, "rwmu-train"), (eval, "rwmu-eval"), (viz, "rwmu-viz"),
                         (repro, "rwmu-repro"))
       for c in _commands(m.build_parser(), name)]


@pytest.mark.parametrize("path, parser", ALL, ids=[p for p, _ in ALL])
def test_every_option_default_is_in_its_help(path, parser):
    missing = [a.option_strings[0] for a in parser._actions
               if a.option_strings and a.default not in (None, False, [], argparse.SUPPRESS)
               and not isinstance(a, (argparse._HelpAction, argparse._VersionAction))
               and "(default: " not in (a.help or "")]
    assert not missing, f"{path}: {', '.join(missing)} do not say their default as '(default: X)'"

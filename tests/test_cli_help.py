"""Every command's --help shows each option's default in one format, "(default: X)"."""

from __future__ import annotations

import argparse
import re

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


TRAINING = [(p, parser) for p, parser in ALL
            if p in ("rwmu-train policy", "rwmu-train sweep", "rwmu-eval imagination", "rwmu-eval select")]


@pytest.mark.parametrize("path, parser", TRAINING, ids=[p for p, _ in TRAINING])
def test_help_leaves_the_departures_to_help_all(path, parser, capsys):
    departures = [a.option_strings[0] for a in parser._actions
                  if a.option_strings and (a.help or "").startswith("[departure]")]
    assert departures, f"{path} has no [departure] option to hide"
    for flag in ("--help", "--help-all"):
        with pytest.raises(SystemExit) as stop:
            parser.parse_args([flag])
        assert stop.value.code == 0
        text = capsys.readouterr().out
        shown = [d for d in departures if re.search(rf"^  {d}\b", text, re.MULTILINE)]  # an option's own entry
        if flag == "--help":
            assert not shown, f"{path} --help shows {shown}"
            assert f"{len(departures)} [departure] options" in text and "--help-all" in text
        else:
            assert shown == departures, f"{path} --help-all misses {sorted(set(departures) - set(shown))}"
    assert [a.option_strings[0] for a in parser._actions
            if a.option_strings and (a.help or "").startswith("[departure]")] == departures  # help restored

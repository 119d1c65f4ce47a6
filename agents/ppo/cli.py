"""``auv-safe train``: one flag per :class:`~agents.ppo.settings.TrainSettings` field.

The flags are derived from the dataclass (type, default, and the field's docstring as the
help), so that every setting is reachable; :data:`CLI_FLAGS` names the few whose flag differs
from the field's name. Run it as::

    auv-safe train --timesteps 100000 --seed 0            # PPO behind the RCBF filter
    auv-safe train --no-filter --timesteps 100000         # plain PPO (collisions terminate)
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import typing
from collections.abc import Callable
from typing import Any

import yaml

import agents.ppo
from agents.ppo.settings import TrainSettings

CLI_FLAGS = {
    "total_timesteps": "timesteps",
    "use_filter": "filter",
    "filter_method": "method",
    "progress_bar": "progress",
}
"""Flags of ``auv-safe train`` whose name differs from the field's (the rest are the field
names with dashes: ``--max-episode-steps``); booleans come as ``--X`` / ``--no-X``."""


def _field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string after each field), first sentence."""
    docs: dict[str, str] = {}
    body = ast.parse(inspect.getsource(cls)).body[0].body  # type: ignore[attr-defined]
    for node, after in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = " ".join(after.value.value.split()).replace("%", "%%")
    return docs


def _optional(convert: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        return None if text.lower() in ("none", "auto") else convert(text)

    parse.__name__ = getattr(convert, "__name__", "value")
    return parse


def _tri_state(text: str) -> bool | None:
    """``auto``/``none``: None; ``yes``/``true``/``1``: True; ``no``/``false``/``0``: False."""
    low = text.lower()
    if low in ("auto", "none"):
        return None
    if low in ("yes", "true", "1", "on"):
        return True
    if low in ("no", "false", "0", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected auto, yes or no, got {text!r}")


def _mapping(text: str) -> dict[str, Any]:
    """A YAML flow mapping, e.g. ``"{n_steps: 64, gamma: 0.995}"``."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise argparse.ArgumentTypeError(f"not a YAML mapping: {text!r} ({exc})") from None
    if not isinstance(data, dict):
        raise argparse.ArgumentTypeError(f"expected a mapping like {{key: value}}, got {text!r}")
    return data


def _scenario_arg(text: str) -> str | dict[str, Any]:
    """A scenario name or file; a ``{...}`` YAML/JSON mapping is a scenario given inline."""
    return _mapping(text) if text.lstrip().startswith("{") else text


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``auv-safe train``: one flag per :class:`TrainSettings` field, derived from
    the dataclass (type, default and help), so that every setting is reachable."""
    defaults = TrainSettings()
    hints = typing.get_type_hints(TrainSettings)
    docs = _field_docs(TrainSettings)
    p = subparsers.add_parser(
        "train",
        help="PPO with the safety filter in the loop",
        description=agents.ppo.__doc__.split("\n\n", 1)[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    for f in dataclasses.fields(TrainSettings):
        flag = "--" + CLI_FLAGS.get(f.name, f.name).replace("_", "-")
        hint = hints[f.name]
        default = getattr(defaults, f.name)
        kwargs: dict[str, Any] = dict(dest=f.name, default=default, help=docs.get(f.name, ""))
        args = typing.get_args(hint)
        if hint is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif hint == (bool | None):
            kwargs.update(type=_tri_state, metavar="{auto,yes,no}")
        elif typing.get_origin(hint) is dict:
            kwargs.update(type=_mapping, metavar="'{KEY: VALUE, ...}'")
        elif hint == (str | dict[str, Any]):
            kwargs.update(type=_scenario_arg)
        elif type(None) in args:
            (inner,) = (a for a in args if a is not type(None))
            kwargs.update(type=_optional(inner), metavar=inner.__name__.upper())
        elif hint in (int, float, str):
            kwargs["type"] = hint
        else:  # a new field of a type this parser does not know must not go unreachable
            raise TypeError(f"TrainSettings.{f.name}: no CLI conversion for {hint!r}")
        p.add_argument(flag, **kwargs)
    p.set_defaults(func=_cmd_train)


def settings_from_args(args: argparse.Namespace) -> TrainSettings:
    """The :class:`TrainSettings` that ``auv-safe train``'s parsed flags describe."""
    return TrainSettings(
        **{f.name: getattr(args, f.name) for f in dataclasses.fields(TrainSettings)}
    )


def _cmd_train(args: argparse.Namespace) -> int:
    from agents.ppo.policy import SETTINGS_FILE
    from agents.ppo.trainer import train  # torch and SB3: only when a run starts

    path = train(settings_from_args(args))
    print(f"saved {path} (settings in {path.parent / SETTINGS_FILE})")
    return 0


__all__ = ["CLI_FLAGS", "add_parser", "settings_from_args"]

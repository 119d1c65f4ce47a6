"""``auv-safe train``: one flag per :class:`~agents.ppo.settings.TrainSettings` field.

The flags are derived from the dataclass (type, default, and the field's docstring as the
help, its reST markup stripped), so that every setting is reachable, and shown in the groups
of :data:`GROUPS`; :data:`CLI_FLAGS` names the few whose flag differs from the field's name
and :data:`CLI_ALIASES` the older spellings still accepted. Run it as::

    auv-safe train --timesteps 100000 --seed 0            # PPO behind the RCBF filter
    auv-safe train --no-filter --timesteps 100000         # plain PPO (collisions terminate)
    auv-safe train --algorithm sac --timesteps 100000     # SAC behind the filter
    auv-safe train --no-filter --terminate-on-collision no --cost-limit 5  # PPO-Lagrangian

(tyro, which CleanRL uses, was measured against this generator: it made the union-typed
``scenario`` a subcommand, the mapping fields nested flags, needed CLI annotations in the
dataclass for the older spellings, and added about 0.35 s to every start.)
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import re
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

import agents
import agents.ppo
from agents.arguments import HelpFormatter, add_alias, scenario_layouts
from agents.ppo.settings import ACTIONS, ALGORITHMS, TrainSettings
from auv_gym.disturbances import DISTURBANCES

CLI_FLAGS = {
    "total_timesteps": "timesteps",
    "use_filter": "filter",
    "progress_bar": "progress",
}
"""Flags of ``auv-safe train`` whose name differs from the field's (the rest are the field
names with dashes: ``--max-episode-steps``); booleans come as ``--X`` / ``--no-X``."""

CLI_ALIASES = {"filter_method": ("--method",)}
"""Older spellings of a field's flag, still accepted (hidden from the help)."""

GROUPS: dict[str, tuple[str, ...]] = {
    "run": ("seed", "total_timesteps", "n_envs", "vec_env", "n_workers", "torch_threads", "device"),
    "algorithm": (
        "algorithm",
        "hyperparams",
        "hyperparam_overrides",
        "normalize",
        "pretrain_fraction",
        "pretrain_true_current",
        "pretrain_ignore_obstacles",
        "pretrain_ghost_fraction",
        "cost_limit",
        "lagrangian_lr",
        "lagrangian_init",
    ),
    "env and scenario": (
        "scenario",
        "disturbance",
        "disturbance_scale",
        "max_episode_steps",
        "terminate_on_collision",
        "terminate_on_goal",
        "reward_weights",
        "cbf_cost",
        "cbf_cost_margin",
    ),
    "safety filter": (
        "use_filter",
        "filter_method",
        "solver",
        "compile",
        "filter_speed_max",
        "intervention_penalty",
        "intervention_end",
        "safe_reset",
        "filtered_share",
    ),
    "observation and action": (
        "action",
        "velocity_max",
        "velocity_max_open",
        "velocity_open_clearance",
        "action_repeat",
        "residual",
        "residual_scale",
        "observe_current",
        "observe_obstacles",
        "observe_goal_direction",
    ),
    "curriculum": (
        "curriculum_steps",
        "random_layout_fraction",
        "random_start_fraction",
        "goal_tolerance_start",
        "goal_tolerance_fraction",
        "goal_tolerance_adapt",
        "goal_tolerance_min",
    ),
    "output": ("out", "checkpoint_freq", "progress_bar", "verbose", "run_name_suffix"),
}
"""The argument groups of ``auv-safe train --help``; every field is in one."""

CHOICES: dict[str, tuple[str, ...]] = {
    "vec_env": ("dummy", "subproc"),
    "action": ACTIONS,
    "algorithm": ALGORITHMS,
    "disturbance": tuple(DISTURBANCES),
}
"""Fields whose flag takes one of a few words (``solver``: :data:`safety.mpc.SOLVERS`)."""

METAVARS = {
    "filter_method": "CBF",
    "hyperparams": "YAML",
    "out": "DIR",
    "device": "DEVICE",
    "run_name_suffix": "TEXT",
}
"""Metavars of the string fields that take something more specific than text."""

HELP_NOTES = {
    "seed": "One training seed (paper, compare and sweep take several: --seeds).",
    "scenario": "random:K: the layout drawn from seed K, as on paper and compare.",
}
"""Said after a field's docstring in its help."""

_ROLE = re.compile(r":[a-z]+:`(~?)([^`]+)`")


def plain(text: str) -> str:
    """A docstring as plain help text: reST roles give their target (``~``: its last part),
    double backticks go, ``%`` is escaped for argparse."""

    def role(match: re.Match[str]) -> str:
        target = match.group(2)
        return target.rsplit(".", 1)[-1] if match.group(1) else target

    text = _ROLE.sub(role, " ".join(text.split()))
    return text.replace("``", "").replace("%", "%%")


def _field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string after each field)."""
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
            docs[node.target.id] = " ".join(after.value.value.split())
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
    """A scenario name or file; a ``{...}`` YAML/JSON mapping is a scenario given inline;
    ``random:K`` the layout drawn from seed K (inline, named ``random-K``). ``random``
    alone is a fresh random layout at every reset."""
    if text.lstrip().startswith("{"):
        return _mapping(text)
    if not text.startswith("random:"):
        return text
    try:
        layouts = scenario_layouts(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if layouts != [text]:
        raise argparse.ArgumentTypeError(
            f"{text!r}: a run trains on one scenario (random:K); --random-layout-fraction "
            "adds fresh random layouts"
        )
    from agents.episode import load_scenario

    layout = load_scenario(text).to_dict()
    layout["name"] = text.replace(":", "-")
    return layout


def _shown(value: Any, tri_state: bool = False) -> str:
    """A default as the help shows it: a path inside the package relative to it."""
    if value is None:
        return "auto" if tri_state else "none"
    if isinstance(value, dict):
        return yaml.safe_dump(value, default_flow_style=True).strip()
    if isinstance(value, str) and Path(value).is_absolute():
        root = Path(agents.__file__).parents[1]
        if Path(value).is_relative_to(root):
            return f"{Path(value).relative_to(root).as_posix()} (package data)"
    return repr(value) if value == "" else str(value)


def _flag_kwargs(name: str, hint: Any, default: Any) -> dict[str, Any]:
    """``add_argument`` keywords of a field of type ``hint``: its type, metavar, action."""
    args = typing.get_args(hint)
    if hint is bool:
        return dict(action=argparse.BooleanOptionalAction)
    if hint == (bool | None):
        return dict(type=_tri_state, metavar="{auto,yes,no}")
    if typing.get_origin(hint) is dict:
        return dict(type=_mapping, metavar="'{KEY: VALUE, ...}'")
    if hint == (str | dict[str, Any]):
        return dict(type=_scenario_arg, metavar="SCENARIO")
    if type(None) in args:
        (inner,) = (a for a in args if a is not type(None))
        return dict(type=_optional(inner), metavar=inner.__name__.upper())
    if name == "solver":
        from safety.mpc import SOLVERS

        return dict(choices=SOLVERS)
    if name in CHOICES:
        return dict(choices=CHOICES[name])
    if hint in (int, float, str):
        return dict(type=hint, metavar=METAVARS.get(name, hint.__name__.upper()))
    # a new field of a type this parser does not know must not go unreachable
    raise TypeError(f"TrainSettings.{name}: no CLI conversion for {hint!r}")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``auv-safe train``: one flag per :class:`TrainSettings` field, derived from
    the dataclass (type, default and help), in the groups of :data:`GROUPS`."""
    defaults = TrainSettings()
    hints = typing.get_type_hints(TrainSettings)
    docs = _field_docs(TrainSettings)
    p = subparsers.add_parser(
        "train",
        help="PPO or SAC with the safety filter in the loop",
        description=plain(agents.ppo.__doc__.split("\n\n", 1)[0]).replace("%%", "%"),
        formatter_class=HelpFormatter,
    )
    grouped = [name for names in GROUPS.values() for name in names]
    fields = {f.name for f in dataclasses.fields(TrainSettings)}
    if sorted(grouped) != sorted(fields):  # every field once, in a group
        raise TypeError(f"GROUPS of auv-safe train: {sorted(set(grouped) ^ fields)}")
    for title, names in GROUPS.items():
        group = p.add_argument_group(title)
        for name in names:
            hint, default = hints[name], getattr(defaults, name)
            kwargs = _flag_kwargs(name, hint, default)
            text = plain(" ".join(filter(None, (docs.get(name, ""), HELP_NOTES.get(name)))))
            flag = "--" + CLI_FLAGS.get(name, name).replace("_", "-")
            if hint is bool:  # the spelling that is the default
                shown = flag if default else "--no-" + flag[2:]
            else:
                shown = _shown(default, tri_state=hint == (bool | None)).replace("%", "%%")
            text = f"{text} (default: {shown})"
            action = group.add_argument(flag, dest=name, default=default, help=text, **kwargs)
            for alias in CLI_ALIASES.get(name, ()):
                add_alias(p, alias, action)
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


__all__ = ["CLI_ALIASES", "CLI_FLAGS", "GROUPS", "add_parser", "plain", "settings_from_args"]

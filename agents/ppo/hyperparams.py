"""PPO's and SAC's hyperparameters: the rl-zoo3 style YAML file and its ``policy_kwargs``.

:func:`load_hyperparams` reads the entry ``AUVObstacle-v0`` of the file a
:class:`~agents.ppo.settings.TrainSettings` names (``agents/hyperparams/ppo.yml`` by
default, ``sac.yml`` for SAC) and applies the settings' overrides. rl-zoo3 writes
``policy_kwargs`` as a Python expression; :func:`parse_policy_kwargs` reads the few forms it
uses from the syntax tree, so a hyperparameter file can never run code.
"""

from __future__ import annotations

import ast
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import yaml

from agents.ppo.settings import DEFAULT_HYPERPARAMS, ENV_ID, SAC_HYPERPARAMS, TrainSettings

POLICY_KWARGS_ACTIVATIONS = frozenset(
    {
        "CELU", "ELU", "GELU", "Hardsigmoid", "Hardswish", "Hardtanh", "LeakyReLU", "LogSigmoid",
        "Mish", "PReLU", "ReLU", "ReLU6", "SELU", "SiLU", "Sigmoid", "Softplus", "Softsign",
        "Tanh", "Tanhshrink",
    }
)  # fmt: skip
"""``torch.nn`` activations that ``policy_kwargs`` may name (``nn.ReLU``, ``torch.nn.Tanh``)."""


def parse_policy_kwargs(text: str) -> dict[str, Any]:
    """rl-zoo3's ``policy_kwargs`` string (a Python expression) as a dict, without ``eval``.

    Allowed: ``dict(key=...)`` calls and ``{...}`` literals with string keys, lists and
    tuples, numbers (signed), strings, booleans, None, and the activations of
    :data:`POLICY_KWARGS_ACTIVATIONS` written ``nn.X`` or ``torch.nn.X``. Anything else (a
    call of another function, an attribute, a name) raises a ValueError naming it.
    """
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"policy_kwargs {text!r} is not a Python expression: {exc.msg}") from None
    kwargs = _PolicyKwargsReader(text).value(tree.body)
    if not isinstance(kwargs, dict):
        raise ValueError(f"policy_kwargs {text!r} must be a dict, got {type(kwargs).__name__}")
    return kwargs


class _PolicyKwargsReader:
    """The value of an allowed ``policy_kwargs`` expression node, one method per node kind."""

    def __init__(self, text: str) -> None:
        self.text = text
        self._readers: dict[type, Callable[[Any], Any]] = {
            ast.Constant: self._constant,
            ast.UnaryOp: self._signed,
            ast.List: self._sequence,
            ast.Tuple: self._sequence,
            ast.Dict: self._dict,
            ast.Call: self._call,
            ast.Attribute: self._activation,
        }

    def reject(self, node: ast.AST, why: str) -> ValueError:
        return ValueError(
            f"policy_kwargs {self.text!r}: {why} ({ast.unparse(node)!r}); allowed are dict(...), "
            "{...}, lists, tuples, numbers, strings, booleans, None and nn.<activation>"
        )

    def value(self, node: ast.AST) -> Any:
        reader = self._readers.get(type(node))
        if reader is None:
            raise self.reject(node, f"a {type(node).__name__} expression")
        return reader(node)

    def _constant(self, node: ast.Constant) -> Any:
        if not isinstance(node.value, (int, float, str, bool, type(None))):
            raise self.reject(node, f"a {type(node.value).__name__} constant")
        return node.value

    def _signed(self, node: ast.UnaryOp) -> Any:
        if not isinstance(node.op, (ast.USub, ast.UAdd)):
            raise self.reject(node, "an operator other than a sign")
        inner = self.value(node.operand)
        if isinstance(inner, bool) or not isinstance(inner, (int, float)):
            raise self.reject(node, "a sign on something other than a number")
        return -inner if isinstance(node.op, ast.USub) else inner

    def _sequence(self, node: ast.List | ast.Tuple) -> list[Any] | tuple[Any, ...]:
        items = [self.value(e) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)

    def _dict(self, node: ast.Dict) -> dict[str, Any]:
        out = {}
        for k, v in zip(node.keys, node.values, strict=True):
            if not (isinstance(k, ast.Constant) and isinstance(k.value, str)):
                raise self.reject(node, "a dict key that is not a string")
            out[k.value] = self.value(v)
        return out

    def _call(self, node: ast.Call) -> dict[str, Any]:
        if not (isinstance(node.func, ast.Name) and node.func.id == "dict") or node.args:
            raise self.reject(node, "a call other than dict(key=value, ...)")
        if any(kw.arg is None for kw in node.keywords):
            raise self.reject(node, "a ** expansion")
        return {kw.arg: self.value(kw.value) for kw in node.keywords}  # type: ignore[misc]

    def _activation(self, node: ast.Attribute) -> type[torch.nn.Module]:
        chain = ast.unparse(node.value)
        if chain in ("nn", "torch.nn") and node.attr in POLICY_KWARGS_ACTIVATIONS:
            return getattr(torch.nn, node.attr)
        raise self.reject(node, "an attribute that is not a torch.nn activation")


def hyperparams_file(settings: TrainSettings) -> Path:
    """The hyperparameter file of a run: ``settings.hyperparams``, except that the default
    (ppo.yml) stands for the algorithm's own file (sac.yml for SAC)."""
    path = Path(settings.hyperparams)
    if settings.algorithm == "sac" and path == DEFAULT_HYPERPARAMS:
        return SAC_HYPERPARAMS
    return path


def load_hyperparams(settings: TrainSettings) -> dict[str, Any]:
    """The hyperparameters of the run's algorithm for ``AUVObstacle-v0`` (from
    :func:`hyperparams_file`), overrides applied,
    policy_kwargs parsed (by :func:`parse_policy_kwargs`, never ``eval``)."""
    path = hyperparams_file(settings)
    if not path.is_file():
        raise FileNotFoundError(f"hyperparameter file {str(path)!r} does not exist")
    data = yaml.safe_load(path.read_text()) or {}
    if ENV_ID not in data:
        raise ValueError(f"{path} has no entry {ENV_ID!r} (keys: {sorted(data)})")
    hp = dict(data[ENV_ID])
    hp.update(settings.hyperparam_overrides)
    kwargs = hp.get("policy_kwargs")
    if isinstance(kwargs, str):  # rl-zoo3 writes policy_kwargs as a Python expression
        hp["policy_kwargs"] = parse_policy_kwargs(kwargs)
    return hp


__all__ = [
    "POLICY_KWARGS_ACTIVATIONS",
    "hyperparams_file",
    "load_hyperparams",
    "parse_policy_kwargs",
]

"""Command-line options derived from the config dataclasses: a default or a help text is never re-typed.

A command declares which dataclasses it takes its settings from; each field
becomes an option whose default is the field's default and whose help is the
field's docstring (:func:`uamp.config.field_docs`), as CleanRL's dataclass CLIs
do. A field's ``metadata`` may rename the option (``cli``), add a short name
(``cli_short``), make it the command's argument (``cli_argument``) or give the
type typed on the command line (``cli_type``, for settings such as a density
that accept a name or a number). An *override* group (a scenario's fields on
top of a preset) gets options with no default: only what the user types
overrides the preset.

The command receives one :class:`Settings` per group: the values, and which of
them the user gave (``given``), so that ``--resume`` can tell "keep the run's
budget" from "--steps 200000".
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import types
import typing
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Annotated, Any, Callable

import typer
from rich.markup import escape

from uamp.config import ConfigError, field_default, field_docs

SIMPLE_TYPES = (int, float, str, bool, Path)
CONTEXT_PARAM = "_cli_context"
"""the parameter typer fills with the command's context (which options the user typed)"""


@dataclass(frozen=True)
class Group:
    """The options of one config dataclass in a command."""

    cls: type
    override: bool = False
    """options default to None (keep the base value): a preset's scenario fields"""
    only: tuple[str, ...] | None = None
    """the fields to expose (default: every field of a simple type)"""
    exclude: tuple[str, ...] = ()
    """fields not to expose"""


@dataclass(frozen=True)
class Derived:
    """One option: where it comes from and what it is called."""

    param: str
    """the Python parameter of the command"""
    group: str
    cls: type
    field: str
    flags: tuple[str, ...]
    default: Any
    override: bool


@dataclass
class Settings:
    """The values of one group as the command line gave them."""

    values: dict[str, Any]
    """every exposed field's value (defaults included; None for an override not given)"""
    given: set[str]
    """the fields the user typed"""
    flags: dict[str, str] = dataclasses.field(default_factory=dict)
    """each field's option, as the user types it"""

    def flag(self, field_name: str) -> str:
        return self.flags.get(field_name, field_name)

    def overrides(self) -> dict[str, Any]:
        """The values that are not None (an override group's: those the user gave)."""
        return {k: v for k, v in self.values.items() if v is not None}

    def build(self, cls: type, **extra: Any) -> Any:
        """``cls`` with these values (and ``extra``) over its defaults."""
        return cls(**{**{k: v for k, v in self.values.items() if v is not None}, **extra})


def _field_type(hint: Any) -> tuple[Any, bool]:
    """(the command-line type of a field, whether it repeats) or (None, False) if it has none."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        arms = [a for a in typing.get_args(hint) if a is not type(None)]
        return _field_type(arms[0]) if len(arms) == 1 else (None, False)
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis and args[0] in SIMPLE_TYPES:
            return args[0], True
        return None, False
    return (hint, False) if hint in SIMPLE_TYPES else (None, False)


def derive_options(group_name: str, group: Group) -> list[tuple[inspect.Parameter, Derived]]:
    """The typer parameters of one group's fields."""
    hints = typing.get_type_hints(group.cls)
    docs = field_docs(group.cls)
    out = []
    for f in fields(group.cls):
        if f.name in group.exclude or (group.only is not None and f.name not in group.only):
            continue
        base, repeats = _field_type(f.metadata.get("cli_type", hints[f.name]))
        if base is None:
            if group.only is not None:
                raise TypeError(f"{group.cls.__name__}.{f.name} has no command-line type")
            continue
        flags = (f.metadata.get("cli", "--" + f.name.replace("_", "-")),)
        if base is bool:  # --flag/--no-flag, so that a True default can be turned off
            flags = (f"{flags[0]}/--no-{flags[0].removeprefix('--')}",)
        if "cli_short" in f.metadata:
            flags += (f.metadata["cli_short"],)
        help_text = docs.get(f.name, "")
        if group.override:
            default: Any = None
            help_text += " [default: the preset's]"
        else:
            try:
                default = field_default(group.cls, f.name)
            except ConfigError:  # a required field: no default
                default = inspect.Parameter.empty
        help_text = escape(help_text)  # units such as [m] are text, not rich markup
        if isinstance(default, tuple):
            default = list(default)
        annotation: Any = list[base] if repeats else base
        if group.override or default is None:
            annotation = typing.Optional[annotation]
        if f.metadata.get("cli_argument"):
            flags = (f.name,)  # an argument is named by its field in messages
            info: Any = typer.Argument(help=help_text, show_default=True, metavar=f.name.upper())
        else:
            info = typer.Option(*flags, help=help_text)
        param = f"{group_name}__{f.name}"
        parameter = inspect.Parameter(param, inspect.Parameter.KEYWORD_ONLY, annotation=Annotated[annotation, info],
                                      default=default)
        out.append((parameter, Derived(param, group_name, group.cls, f.name, flags, default, group.override)))
    return out


def with_settings(**groups: Group) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a command whose parameters ``NAME: Settings`` are filled from the ``groups``.

    The command's own parameters (paths, flags that are no setting) stay as declared."""
    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        sig = inspect.signature(fn, eval_str=True)  # annotations resolved in fn's module, not here
        own = [p for name, p in sig.parameters.items() if name not in groups]
        derived: list[Derived] = []
        generated: list[inspect.Parameter] = []
        for name, group in groups.items():
            for parameter, d in derive_options(name, group):
                generated.append(parameter)
                derived.append(d)
        positional = [p for p in generated if _is_argument(p)]
        keyword = [p for p in generated if not _is_argument(p)]
        flags = {name: d.flags[0].split("/")[0] for d in derived for name in (d.field, f"{d.group}.{d.field}")}

        @functools.wraps(fn)
        def wrapper(**kwargs: Any) -> Any:
            try:
                return _call(kwargs)
            except ConfigError as exc:  # name the option the user typed, not the field behind it
                if type(exc) is ConfigError and exc.field_name in flags and \
                        str(exc).startswith(f"invalid {exc.field_name}="):
                    raise ConfigError(flags[exc.field_name], exc.value, exc.allowed) from None
                raise

        def _call(kwargs: dict[str, Any]) -> Any:
            ctx = kwargs.pop(CONTEXT_PARAM, None)
            settings = {name: Settings({}, set(), {d.field: d.flags[0].split("/")[0] for d in derived
                                                   if d.group == name}) for name in groups}
            for d in derived:
                value = kwargs.pop(d.param)
                if isinstance(value, list):
                    value = tuple(value)
                settings[d.group].values[d.field] = value
                source = ctx.get_parameter_source(d.param) if ctx is not None else None
                if source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP"):
                    settings[d.group].given.add(d.field)
            return fn(**kwargs, **settings)

        context = inspect.Parameter(CONTEXT_PARAM, inspect.Parameter.KEYWORD_ONLY, annotation=typer.Context)
        params = [*positional, *[p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own], *keyword, context]
        wrapper.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
        wrapper.__annotations__ = {p.name: p.annotation for p in params}
        del wrapper.__wrapped__  # typer must read the signature above, not fn's
        wrapper.derived_options = derived  # type: ignore[attr-defined]  # copied by every wrapper around it
        return wrapper
    return decorate


def _is_argument(p: inspect.Parameter) -> bool:
    meta = typing.get_args(p.annotation)[1:] if typing.get_origin(p.annotation) is Annotated else ()
    return any(isinstance(m, typer.models.ArgumentInfo) for m in meta)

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

Every path the command writes is checked before it runs (:func:`check_output`): an
option whose annotation carries :data:`OUTPUT_FILE` or :data:`OUTPUT_FOLDER`, or a
settings field whose metadata says ``output`` ("file" or "folder"), so that a path
that cannot be written is refused in one line before any SUMO starts, not after
the work.

A command may also read its settings from a YAML file (``with_settings(...,
config_file=True)``: ``--config FILE``): one key per option, the option's long
name without its dashes (``steps``, ``lr``, ``episodes_per_iteration``; ``-`` or
``_``), its value as the option takes it (a list for a repeated option, ``null``
for "the preset's" or none). An option typed on the command line overrides the
file; a key that names no option is refused in one line with the closest key.
:func:`settings_yaml` writes the same format (``--print-config``).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import types
import typing
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Annotated, Any, Callable, Iterable, Optional

import typer
import yaml
from rich.markup import escape

from uamp.atomic import OutputPathError, writable_problem
from uamp.config import ConfigError, did_you_mean, field_default, field_docs, is_integer

SIMPLE_TYPES = (int, float, str, bool, Path)
CONTEXT_PARAM = "_cli_context"
"""the parameter typer fills with the command's context (which options the user typed)"""
CONFIG_PARAM = "_cli_config"
"""the parameter of ``--config FILE`` (commands with ``config_file=True``)"""


class SettingsFileError(ValueError):
    """A settings file (``--config``) that cannot be used, and why, in one line."""


@dataclass(frozen=True)
class Output:
    """Marks a path option as one the command writes (in its ``Annotated`` type): checked by
    :func:`with_settings` before the command runs."""

    folder: bool = False
    """a folder that files go into (a run folder, a store), else a file"""


OUTPUT_FILE, OUTPUT_FOLDER = Output(), Output(folder=True)


def check_output(path: Path, option: str, *, folder: bool = False) -> None:
    """Refuse, in one line (:class:`~uamp.atomic.OutputPathError`, exit code 2), a path the command
    could not write (:func:`uamp.atomic.writable_problem`): called before the work, so that the
    work is not lost to a path that fails at its end."""
    problem = writable_problem(Path(path), folder=folder)
    if problem is not None:
        raise OutputPathError(f"cannot write {path} ({option}): {problem}")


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
    base: Any = str
    """the type of one value on the command line (int, float, str, bool, Path)"""
    repeats: bool = False
    """the option repeats (a list of values)"""
    output: Output | None = None
    """the path is one the command writes (the field's metadata ``output``: "file" or "folder")"""

    @property
    def key(self) -> str:
        """Its key in a settings file: the long name without dashes, ``_`` for ``-`` (``--steps``: ``steps``)."""
        return self.flags[0].split("/")[0].lstrip("-").replace("-", "_")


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
        output = {"file": OUTPUT_FILE, "folder": OUTPUT_FOLDER}.get(f.metadata.get("output", ""))
        out.append((parameter, Derived(param, group_name, group.cls, f.name, flags, default, group.override, base,
                                       repeats, output)))
    return out


def with_settings(*, config_file: bool = False, **groups: Group) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a command whose parameters ``NAME: Settings`` are filled from the ``groups``.

    The command's own parameters (paths, flags that are no setting) stay as declared. With
    ``config_file``, ``--config FILE`` gives the settings the command line does not
    (:func:`read_settings_file`); a value from the file counts as given."""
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
            path = kwargs.pop(CONFIG_PARAM, None)
            from_file = read_settings_file(path, derived) if path is not None else {}
            settings = {name: Settings({}, set(), {d.field: d.flags[0].split("/")[0] for d in derived
                                                   if d.group == name}) for name in groups}
            for d in derived:
                value = kwargs.pop(d.param)
                source = ctx.get_parameter_source(d.param) if ctx is not None else None
                typed = source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP")
                if not typed and d.param in from_file:  # the command line overrides the file
                    value = from_file[d.param]
                if isinstance(value, list):
                    value = tuple(value)
                settings[d.group].values[d.field] = value
                if typed or d.param in from_file:
                    settings[d.group].given.add(d.field)
            outputs = [(kwargs[p.name], p.name, mark) for p in own for mark in _outputs(p)]
            outputs += [(settings[d.group].values[d.field], d.flags[0], d.output) for d in derived if d.output]
            for path, option, mark in outputs:
                if path is not None:
                    check_output(path, _option_name(option, own), folder=mark.folder)
            return fn(**kwargs, **settings)

        context = inspect.Parameter(CONTEXT_PARAM, inspect.Parameter.KEYWORD_ONLY, annotation=typer.Context)
        config = inspect.Parameter(CONFIG_PARAM, inspect.Parameter.KEYWORD_ONLY, default=None, annotation=Annotated[
            Optional[Path], typer.Option("--config", metavar="FILE", help=(
                "read the settings from this YAML file: one key per option, its name without the dashes "
                "(steps: 100000); an option typed beside it overrides the file"))])
        params = [*positional, *[p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own], *keyword,
                  *([config] if config_file else []), context]
        wrapper.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
        wrapper.__annotations__ = {p.name: p.annotation for p in params}
        del wrapper.__wrapped__  # typer must read the signature above, not fn's
        wrapper.derived_options = derived  # type: ignore[attr-defined]  # copied by every wrapper around it
        return wrapper
    return decorate


FILE_KINDS: dict[Any, str] = {bool: "true or false", int: "an integer", float: "a number", str: "a text",
                              Path: "a path"}
"""what a settings file's value of each option type must be"""


def read_settings_file(path: Path, derived: Iterable[Derived]) -> dict[str, Any]:
    """The values a settings file (YAML, ``key: value``) gives, by the parameter of their option, as
    the command line would give them; :class:`SettingsFileError` in one line for a file that does
    not read, a key that names no option (with the closest one) or a value of the wrong kind.
    A key is :attr:`Derived.key` (``-`` and ``_`` alike); ``null`` is "the preset's" for an
    override, or none for a setting that may be none."""
    by_key = {d.key: d for d in derived}
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SettingsFileError(f"cannot read settings file {path}: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        raise SettingsFileError(f"{path}: {where}not valid YAML: {getattr(exc, 'problem', None) or exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise SettingsFileError(f"{path}: key: value lines are needed (the options without their dashes), "
                                f"not a {type(data).__name__}")
    values = {}
    for key, value in data.items():
        d = by_key.get(str(key).lstrip("-").replace("-", "_"))
        if d is None:
            raise SettingsFileError(f"{path}: unknown key {key!r}: {did_you_mean(key, by_key)}the keys are the "
                                    f"command's options without their dashes: {', '.join(by_key)}")
        values[d.param] = _file_value(path, str(key), value, d)
    return values


def _file_value(path: Path, key: str, value: Any, d: Derived) -> Any:
    """A settings file's ``value`` of option ``d`` as the command line would give it."""
    if value is None:
        if d.default is None:
            return None
        raise SettingsFileError(f"{path}: invalid {key}=null: {_file_kind(d)}")
    if d.repeats:
        return [_file_item(path, key, v, d) for v in (value if isinstance(value, list) else [value])]
    if isinstance(value, list):
        raise SettingsFileError(f"{path}: invalid {key}={value!r}: {_file_kind(d)}, one value")
    return _file_item(path, key, value, d)


def _file_item(path: Path, key: str, value: Any, d: Derived) -> Any:
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    converted = {bool: value if isinstance(value, bool) else None,
                 int: value if is_integer(value) else None,
                 float: float(value) if number and math.isfinite(value) else None,
                 str: str(value) if isinstance(value, str) or number else None,
                 Path: Path(value) if isinstance(value, str) else None}.get(d.base)
    if converted is None:
        raise SettingsFileError(f"{path}: invalid {key}={value!r}: {_file_kind(d)}")
    return converted


def _file_kind(d: Derived) -> str:
    """What a settings file's value of ``d`` must be, as an error says it."""
    kind = FILE_KINDS.get(d.base, "a value")
    if d.repeats:
        kind = f"{kind}, or a list of them"
    return kind + (", or null" if d.default is None else "")


def settings_yaml(groups: Iterable[Settings], header: str = "") -> str:
    """``groups``' values as a settings file (:func:`read_settings_file` reads it back to the same
    values): every option by its key in their order, ``null`` for "the preset's" or none, a list
    for a repeated option; ``header`` as comment lines above."""
    data: dict[str, Any] = {}
    for settings in groups:
        for field_name, value in settings.values.items():
            key = settings.flag(field_name).lstrip("-").replace("-", "_")
            data[key] = list(value) if isinstance(value, tuple) else str(value) if isinstance(value, Path) else value
    comments = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comments + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, allow_unicode=True)


def _outputs(p: inspect.Parameter) -> list[Output]:
    """The :class:`Output` marks in a parameter's ``Annotated`` type."""
    meta = typing.get_args(p.annotation)[1:] if typing.get_origin(p.annotation) is Annotated else ()
    return [m for m in meta if isinstance(m, Output)]


def _option_name(name: str, own: list[inspect.Parameter]) -> str:
    """How the user typed the option of a parameter of the command (``json_path``: ``--json``)."""
    for p in own:
        if p.name == name:
            meta = typing.get_args(p.annotation)[1:] if typing.get_origin(p.annotation) is Annotated else ()
            for m in meta:
                # in an Annotated type typer reads a first name given as the default as a declaration
                decls = [d for d in (getattr(m, "default", None), *(getattr(m, "param_decls", None) or ()))
                         if isinstance(d, str) and d.startswith("--")]
                if decls:
                    return decls[0].split("/")[0]
            return "--" + name.replace("_", "-")
    return name.split("/")[0]


def _is_argument(p: inspect.Parameter) -> bool:
    meta = typing.get_args(p.annotation)[1:] if typing.get_origin(p.annotation) is Annotated else ()
    return any(isinstance(m, typer.models.ArgumentInfo) for m in meta)

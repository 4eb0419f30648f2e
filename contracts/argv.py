"""Process configs as frozen dataclasses that write their own command line and read it back.

The launcher never assembles an argument list by hand: it fills a config and calls
``to_argv()``; the process calls ``from_args(argv)`` and gets an equal config back (a test
round-trips every field of every process config). Each field that is on the command line says
so with ``option(...)``: its flag, its help, and the ``Codec`` between value and text. A field
whose type is itself such a dataclass is ``nested(...)``: its flags are the outer one's too.

Values are always written ``--flag=TEXT``, so a value that starts with a minus sign (a latitude)
is never taken for an option. A ``None`` value and a ``False`` switch write nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Self, TypeVar

from contracts.errors import ConfigError
from contracts.faults import FaultPlan
from contracts.mavlink_url import MavlinkUrl, parse_url

Address = tuple[str, int]


@dataclass(frozen=True)
class Codec:
    """Between a field's value and its text on the command line."""

    parse: Callable[[str], Any]
    format: Callable[[Any], str]
    metavar: str | None = None


def _floats(count: int, metavar: str) -> Codec:
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(_finite(x) for x in text.split(","))
        except ValueError:
            values = ()
        if len(values) != count:
            raise argparse.ArgumentTypeError(f"expected {metavar}, got {text!r}")
        return values

    return Codec(parse, lambda v: ",".join(repr(float(x)) for x in v), metavar)


def _address(text: str) -> Address:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a JSON object: {exc}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {type(value).__name__}")
    return value


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


INT = Codec(int, str)
FLOAT = Codec(_finite, repr)
"""A finite number: no NaN or infinity reaches a process from its command line."""
STR = Codec(str, str)
PATH = Codec(Path, str, "FILE")
ADDRESS = Codec(_address, lambda a: f"{a[0]}:{a[1]}", "HOST:PORT")
JSON = Codec(_json_object, lambda v: json.dumps(v, sort_keys=True, separators=(",", ":")), "JSON")
PAIR = _floats(2, "A,B")
TRIPLE = _floats(3, "A,B,C")


def _url(text: str) -> MavlinkUrl:
    try:
        return parse_url(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _faults(text: str) -> FaultPlan:
    try:
        return FaultPlan.from_json(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


FAULTS = Codec(_faults, lambda f: f.to_json(), "JSON")
"""A ``contracts.faults.FaultPlan`` (the faults a scenario scripts in a process)."""
URL = Codec(_url, lambda u: u.url, "URL")
"""A MAVLink connection URL (``contracts.mavlink_url``)."""
SWITCH = Codec(bool, str)
"""A flag without a value: present means True."""


@dataclass(frozen=True)
class _Option:
    flag: str
    help: str
    codec: Codec
    repeated: bool = False


def option(
    flag: str,
    help: str,
    codec: Codec,
    default: Any = dataclasses.MISSING,
    default_factory: Callable[[], Any] | Any = dataclasses.MISSING,
    repeated: bool = False,
) -> Any:
    """A dataclass field on the command line as ``flag``. ``repeated``: the field is a tuple and
    the flag is given once per item (``--attach A --attach B``)."""
    return dataclasses.field(
        default=default, default_factory=default_factory, metadata={"argv": _Option(flag, help, codec, repeated)}
    )


@dataclass(frozen=True)
class _Nested:
    cls: type[ArgvConfig]


def nested(cls: type[ArgvConfig], default_factory: Callable[[], Any] | None = None) -> Any:
    """A field holding another ``ArgvConfig``, whose flags are written and read with the outer's."""
    return dataclasses.field(default_factory=default_factory or cls, metadata={"argv": _Nested(cls)})


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


class ArgvConfig:
    """Mixin of a frozen dataclass whose ``option`` and ``nested`` fields make its command line."""

    PROG: ClassVar[str] = "python"

    @classmethod
    def _fields(cls) -> list[tuple[dataclasses.Field, _Option | _Nested]]:
        return [(f, f.metadata["argv"]) for f in dataclasses.fields(cls) if "argv" in f.metadata]  # type: ignore[arg-type]

    def to_argv(self) -> list[str]:
        """The command line that ``from_args`` turns back into this config."""
        out: list[str] = []
        for f, spec in self._fields():
            value = getattr(self, f.name)
            if isinstance(spec, _Nested):
                out += value.to_argv()
            elif spec.codec is SWITCH:
                out += [spec.flag] if value else []
            elif value is not None:
                out += [f"{spec.flag}={spec.codec.format(v)}" for v in (value if spec.repeated else (value,))]
        return out

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
        """Declare every flag of this config (and of its nested ones) on ``parser``."""
        for f, spec in cls._fields():
            if isinstance(spec, _Nested):
                spec.cls.add_arguments(parser)
                continue
            default = _default(f)
            required = default is dataclasses.MISSING
            if spec.codec is SWITCH:
                parser.add_argument(spec.flag, action="store_true", help=spec.help)
            elif spec.repeated:
                parser.add_argument(
                    spec.flag,
                    action="append",
                    type=spec.codec.parse,
                    default=None,
                    metavar=spec.codec.metavar,
                    help=spec.help,
                )
            else:
                shown = "" if required or default is None else f" (default: {_shown(spec.codec, default)})"
                parser.add_argument(
                    spec.flag,
                    type=spec.codec.parse,
                    required=required,
                    default=None if required else default,
                    metavar=spec.codec.metavar,
                    help=spec.help + shown,
                )

    @classmethod
    def parser(cls) -> argparse.ArgumentParser:
        parser = argparse.ArgumentParser(prog=cls.PROG, description=(cls.__doc__ or "").split("\n")[0])
        cls.add_arguments(parser)
        return parser

    @classmethod
    def from_namespace(cls, args: argparse.Namespace) -> Self:
        """The config of parsed arguments; ``ConfigError`` when the values do not make one."""
        values: dict[str, Any] = {}
        for f, spec in cls._fields():
            if isinstance(spec, _Nested):
                values[f.name] = spec.cls.from_namespace(args)
            else:
                value = getattr(args, spec.flag.lstrip("-").replace("-", "_"))
                values[f.name] = tuple(value or ()) if spec.repeated else value
        try:
            return cls(**values)
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"{cls.PROG}: {exc}") from exc

    @classmethod
    def from_args(cls, argv: Sequence[str]) -> Self:
        """Parse ``argv`` (argparse exits with a usage message on a malformed one)."""
        return cls.from_namespace(cls.parser().parse_args(list(argv)))


def _shown(codec: Codec, value: Any) -> str:
    try:
        return codec.format(value)
    except (TypeError, ValueError, IndexError):
        return str(value)


C = TypeVar("C", bound=ArgvConfig)


def read_group(path: Path, member: type[C]) -> tuple[C, ...]:
    """The members of a group file (a JSON list of argument lists, as ``write_group`` writes it)."""
    try:
        lists = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--group {path}: {exc}") from exc
    if not isinstance(lists, list) or not lists or not all(isinstance(a, list) for a in lists):
        raise ConfigError(f"--group {path}: expected a non-empty JSON list of argument lists")
    return tuple(member.from_args([str(x) for x in a]) for a in lists)


def write_group(path: Path, members: Sequence[ArgvConfig]) -> None:
    """The group file that ``--group`` reads: each member's ``to_argv()``."""
    path.write_text(json.dumps([m.to_argv() for m in members], indent=1))


def parse_args(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> argparse.Namespace:
    """``parser.parse_args``, where an option's value may start with a minus sign: argparse takes
    ``--home -35.36,149.17,584`` for two options (only a plain negative number passes), so each
    ``--opt VALUE`` whose option takes a value and whose value starts with ``-`` and a digit or
    a point is passed as ``--opt=VALUE``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    joined: list[str] = []
    i = 0
    while i < len(argv):
        action = parser._option_string_actions.get(argv[i]) if argv[i].startswith("--") else None
        if action is None:
            action = _subcommand_option(parser, joined, argv[i])
        value = argv[i + 1] if i + 1 < len(argv) else ""
        negative = len(value) > 1 and value[0] == "-" and value[1] in "0123456789."
        if action is not None and action.nargs != 0 and negative:
            joined.append(f"{argv[i]}={value}")
            i += 2
        else:
            joined.append(argv[i])
            i += 1
    return parser.parse_args(joined)


def _subcommand_option(parser: argparse.ArgumentParser, before: list[str], token: str) -> argparse.Action | None:
    """The action of ``token`` in the subcommand named first in ``before``, if any."""
    if not token.startswith("--"):
        return None
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for word in before:
                if word in action.choices:
                    return action.choices[word]._option_string_actions.get(token)
    return None

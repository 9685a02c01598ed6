"""PDP actions as objects (seed WH-22): what a switch kind checks at load, when it is enabled, how it shows,
what a press does; and the registry that maps a panel file's ``kind`` to its class.

Two halves. The static half (:attr:`Action.kind`, :attr:`Action.arity`, :meth:`Action.check`) needs no
live model, so the panel file's parser validates with it. The live half (:meth:`Action.enabled`,
:meth:`Action.state`, :meth:`Action.press`, :meth:`Action.legend`) is an instance bound to the feature model
that owns the kind. A feature model (:class:`Feature`) lists its action classes, the ``enabled_if``
conditions and legend fields it answers, and the station-only C&W conditions it raises; the registry is
assembled from the feature classes (:mod:`workstation_ui.model.registry`), so a new kind in an existing
feature touches that feature's module only.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping
from typing import Any, ClassVar, Generic, TypeVar

from server.protocol import messages as msg
from workstation_ui.model.panel_types import ActionRef, PanelConfigError, PanelFacts, SwitchDef

F = TypeVar("F", bound="Feature")


class Action(ABC, Generic[F]):
    """One PDP action kind, bound to the feature model that owns it.

    A switch's state is derived every time, never stored: ``latched`` when its function is the one in force,
    ``lit`` when it partly is, ``unlit`` otherwise; ``disabled`` while :meth:`enabled` is false.
    """

    kind: ClassVar[str]
    arity: ClassVar[int] = 0

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        """Why ``args`` (already ``arity`` long) are wrong in this panel file, or None; at load time."""
        return None

    def __init__(self, feature: F) -> None:
        self.feature = feature

    def enabled(self, args: tuple[str, ...]) -> bool:
        """Whether a press can do anything the robot side would accept. What an action needs is checked
        here, not left to a switch's ``enabled_if``, so no panel file can wire a switch that must be refused."""
        return True

    def state(self, args: tuple[str, ...]) -> str:
        """``latched``, ``lit`` or ``unlit``; asked only while :meth:`enabled`."""
        return "unlit"

    @abstractmethod
    def press(self, args: tuple[str, ...]) -> None:
        """What a press does (the station has checked it is enabled)."""

    def legend(self, args: tuple[str, ...]) -> tuple[str, ...] | None:
        """A legend that replaces the panel file's (e.g. a procedure slot names its procedure); None: keep it."""
        return None


class Feature:
    """A feature model: holds its state, owns its PDP action kinds, answers its conditions and legend fields.

    Subclasses set the class attributes; the hooks below default to doing nothing.
    """

    ACTIONS: ClassVar[tuple[type[Action[Any]], ...]] = ()
    CONDITIONS: ClassVar[tuple[str, ...]] = ()
    """``enabled_if`` names this feature answers (:meth:`condition`)."""
    STATION_CONDITIONS: ClassVar[tuple[str, ...]] = ()
    """C&W conditions only the station can see, which an annunciator may name as ``station``."""

    def condition(self, name: str) -> bool:
        raise KeyError(f"{type(self).__name__} has no condition {name!r}")

    def legend_fields(self) -> dict[str, str]:
        """Values of the ``{field}`` placeholders a legend line may use."""
        return {}

    def station_conditions(self) -> list[str]:
        """Which of :attr:`STATION_CONDITIONS` hold now."""
        return []

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        """A new telemetry sample has been taken (``last`` is the one before)."""

    def on_info(self, info: msg.Info) -> None:
        """``fts/info`` has arrived."""


class ActionRegistry:
    """The static registry: every action kind, condition and station C&W condition of some feature classes.

    Raises:
        ValueError: When two features claim the same kind or condition.
    """

    def __init__(self, features: Iterable[type[Feature]]) -> None:
        self.features = tuple(features)
        self.kinds: dict[str, type[Action[Any]]] = {}
        self.owners: dict[str, type[Feature]] = {}
        """Each action kind's feature class."""
        self.conditions: dict[str, type[Feature]] = {}
        self.station_conditions: dict[str, type[Feature]] = {}
        for feature in self.features:
            for cls in feature.ACTIONS:
                _claim(self.owners, cls.kind, feature, "action kind")
                self.kinds[cls.kind] = cls
            for name in feature.CONDITIONS:
                _claim(self.conditions, name, feature, "condition")
            for name in feature.STATION_CONDITIONS:
                _claim(self.station_conditions, name, feature, "station condition")

    def extended(self, *features: type[Feature]) -> ActionRegistry:
        """This registry with more feature classes (a station with a feature of its own)."""
        return ActionRegistry((*self.features, *features))

    def parse(self, text: str) -> ActionRef:
        """``kind:arg:arg`` as a reference, its kind known and its argument count right.

        Raises:
            PanelConfigError: Naming the kinds known, or the arity.
        """
        kind, *args = text.split(":")
        cls = self.kinds.get(kind)
        if cls is None:
            raise PanelConfigError(f"unknown action {kind!r} in {text!r}; known: {', '.join(self.kinds)}")
        if len(args) != cls.arity:
            raise PanelConfigError(f"action {text!r} takes {cls.arity} argument(s)")
        return ActionRef(kind, tuple(args))

    def check(self, ref: ActionRef, facts: PanelFacts) -> str | None:
        return self.kinds[ref.kind].check(ref.args, facts)


def _claim(table: dict[str, Any], name: str, owner: Any, what: str) -> None:
    if name in table and table[name] is not owner:
        raise ValueError(f"{what} {name!r} is claimed by both {table[name].__name__} and {owner.__name__}")
    table[name] = owner


class LiveActions:
    """The live registry: each action kind bound to its feature model's instance, for the PDP faces and presses.

    Raises:
        ValueError: When a kind ``used`` by the panel file has no feature among ``features``.
    """

    def __init__(self, features: Iterable[Feature], used: Iterable[str] = ()) -> None:
        self.features = tuple(features)
        self.actions: dict[str, Action[Any]] = {}
        self.conditions: dict[str, Feature] = {}
        for feature in self.features:
            for cls in type(feature).ACTIONS:
                self.actions[cls.kind] = cls(feature)
            for name in type(feature).CONDITIONS:
                self.conditions[name] = feature
        missing = sorted(set(used) - set(self.actions))
        if missing:
            raise ValueError(f"the panel uses action kind(s) {missing} that no feature of this station owns")

    def enabled(self, sw: SwitchDef) -> bool:
        if not self.actions[sw.action.kind].enabled(sw.action.args):
            return False
        return sw.enabled_if is None or self.conditions[sw.enabled_if].condition(sw.enabled_if)

    def state(self, sw: SwitchDef) -> str:
        if not self.enabled(sw):
            return "disabled"
        return self.actions[sw.action.kind].state(sw.action.args)

    def legend(self, sw: SwitchDef, fields: Mapping[str, str] | None = None) -> tuple[str, ...]:
        """The face's legend: the action's own, else the panel file's with ``{field}`` filled in."""
        own = self.actions[sw.action.kind].legend(sw.action.args)
        if own is not None:
            return own
        if not any("{" in line for line in sw.legend):
            return sw.legend
        values = self.legend_fields() if fields is None else fields
        return tuple(_fill(line, values) for line in sw.legend)

    def legend_fields(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for feature in self.features:
            out.update(feature.legend_fields())
        return out

    def press(self, sw: SwitchDef) -> None:
        self.actions[sw.action.kind].press(sw.action.args)

    def station_conditions(self) -> list[str]:
        return [c for feature in self.features for c in feature.station_conditions()]


def _fill(line: str, values: Mapping[str, str]) -> str:
    if "{" not in line:
        return line
    try:
        return line.format(**values)
    except (KeyError, IndexError, ValueError):
        return line

"""Observers: objects that watch a run without steering it.

Every stage of a run (a coarse timestep, an estimate, a design, a closed-loop iteration, a
branch point, ...) announces itself as ``(topic, record)`` to the observers attached to it. A
recorder writes the records to a log, a progress bar counts points; neither can change what the
algorithm does. Records are attrs objects; topics are plain strings. :data:`TOPICS` lists the
core's own; a plugin or observer may announce topics of its own (``"my_plugin.stats"``), named
by :func:`check_topic`'s rule, and readers that do not know them skip them with a warning.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterable
from typing import Any, Protocol, runtime_checkable

log = logging.getLogger(__name__)

TOPICS = (
    "config",
    "coarse_step",
    "failed_step",
    "estimate",
    "design",
    "closed_loop",
    "branch_point",
    "special_point",
    "stop",
    "error",
    "sweep",
)
"""The core's topics, in the order a reader should expect to meet them."""

TOPIC_PATTERN = re.compile(r"[a-z0-9_./-]{1,200}")
"""What a topic name may be: lower-case letters, digits and ``_ . / -``, at most 200 of them
(MCAP channel names Foxglove shows as they are; plugins prefix theirs, ``"my_plugin.stats"``)."""


def check_topic(topic: object) -> str:
    """``topic`` if it is a valid topic name (see :data:`TOPIC_PATTERN`).

    :raises ValueError: naming the topic and the rule.
    """
    if isinstance(topic, str) and TOPIC_PATTERN.fullmatch(topic):
        return topic
    raise ValueError(f"topic {topic!r} is not a valid topic name: use 1 to 200 characters "
                     "from a-z, 0-9 and _ . / - (e.g. 'my_plugin.stats')")


@runtime_checkable
class Observer(Protocol):
    """Anything with ``notify(topic, record)``."""

    def notify(self, topic: str, record: Any) -> None:
        """Receive one record; must not raise to steer the run."""
        ...


class Broadcast:
    """Fans records out to observers; a failing observer is logged, never fatal to the run."""

    def __init__(self, observers: Iterable[Observer] = ()) -> None:
        self._observers: list[Observer] = list(observers)

    def attach(self, observer: Observer) -> None:
        self._observers.append(observer)

    def notify(self, topic: str, record: Any) -> None:
        """Tell every observer; a malformed topic name is a programming error (ValueError)."""
        check_topic(topic)
        for observer in self._observers:
            try:
                observer.notify(topic, record)
            except Exception:  # an observer must never take the run down
                log.exception("observer %r failed on topic %r", observer, topic)


def announce(observers: Broadcast | None, result: Any) -> Any:
    """Tell ``observers`` about an estimate (topic ``"estimate"``) and hand the result back."""
    if observers is not None:
        observers.notify("estimate", result)
    return result


class Collect:
    """An observer that keeps every ``(topic, record)`` it is told, in order."""

    def __init__(self) -> None:
        self.records: list[tuple[str, Any]] = []

    def notify(self, topic: str, record: Any) -> None:
        self.records.append((topic, record))

    def of(self, topic: str) -> list[Any]:
        """The records of one topic, in order."""
        return [record for name, record in self.records if name == topic]

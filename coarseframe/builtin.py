"""The components that ship with coarseframe, registered through the same hooks as any plugin."""

from __future__ import annotations

"""Persistence: one SQLite file (WAL) holding the plan and its edits, airframe bindings,
commands issued and the event log, so a restarted OCU loses nothing."""

from ocu.store._db import Database
from ocu.store._records import Binding, CommandRecord, EditRecord, Event, PlanRecord

__all__ = ["Binding", "CommandRecord", "Database", "EditRecord", "Event", "PlanRecord"]

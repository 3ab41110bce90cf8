"""A bounded first-in first-out store on disk (SQLite) for records waiting for a broker.

Records are kept until ``remove`` says they were delivered, across broker outages and daemon
restarts. Beyond ``max_records`` the oldest are deleted and counted in ``dropped``; the count of
records stored is the file's (read at open, changed only by committed transactions). Small
key/value settings (the Sparkplug bdSeq) live in the same file. One thread uses a spool.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from appliance.errors import OutputError

SCHEMA = """
CREATE TABLE IF NOT EXISTS records (id INTEGER PRIMARY KEY AUTOINCREMENT, body TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS settings (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


class Spool:
    """``path``: the SQLite file (its folder is made); ``max_records``: the bound."""

    def __init__(self, path: str | Path, max_records: int) -> None:
        self.path = Path(path)
        self.max_records = max_records
        self.dropped = 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.executescript(SCHEMA)
        except (OSError, sqlite3.Error) as exc:
            raise OutputError(f"store-and-forward buffer {self.path}: cannot open: {exc}") from exc
        self._count = self._db.execute("SELECT COUNT(*) FROM records").fetchone()[0]

    def __len__(self) -> int:
        return self._count

    def append(self, records: Sequence[Any]) -> None:
        """Store records (JSON-able) at the tail; drop the oldest beyond the bound. The counts
        change only once the transaction is committed: a failed commit (disk full) raises
        sqlite3.Error with the file and the counts as they were."""
        if not records:
            return
        excess = max(0, self._count + len(records) - self.max_records)
        with self._db:
            self._db.execute("BEGIN")
            self._db.executemany("INSERT INTO records (body) VALUES (?)",
                                 [(json.dumps(r, separators=(",", ":")),) for r in records])
            if excess > 0:
                self._db.execute("DELETE FROM records WHERE id IN (SELECT id FROM records "
                                 "ORDER BY id LIMIT ?)", (excess,))
        self._count += len(records) - excess
        self.dropped += excess

    def head(self, limit: int, after: int = 0) -> list[tuple[int, Any]]:
        """Up to ``limit`` oldest records with an id above ``after``: (id, record)."""
        rows = self._db.execute("SELECT id, body FROM records WHERE id > ? ORDER BY id LIMIT ?",
                                (after, limit)).fetchall()
        return [(row_id, json.loads(body)) for row_id, body in rows]

    def last_id(self) -> int:
        """The id of the newest stored record (0: none)."""
        return self._db.execute("SELECT COALESCE(MAX(id), 0) FROM records").fetchone()[0]

    def remove(self, ids: Iterable[int]) -> None:
        ids = list(ids)
        if not ids:
            return
        with self._db:
            self._db.execute("BEGIN")
            cursor = self._db.executemany("DELETE FROM records WHERE id = ?", [(i,) for i in ids])
            removed = cursor.rowcount if cursor.rowcount >= 0 else len(ids)
        self._count -= removed  # once committed

    def setting(self, key: str, default: str = "") -> str:
        row = self._db.execute("SELECT value FROM settings WHERE key = ?", (key,)).fetchone()
        return row[0] if row else default

    def set_setting(self, key: str, value: str) -> None:
        self._db.execute("INSERT OR REPLACE INTO settings (key, value) VALUES (?, ?)", (key, value))

    def close(self) -> None:
        self._db.close()

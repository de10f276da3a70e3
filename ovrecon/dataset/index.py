"""An on-disk sqlite index of nuScenes tables, so one scene opens without loading the database.

The index is built on first open by streaming each table (`iter_json_array`), and reused
while its key matches: the key hashes every table's name, size and modification time, so
editing or replacing a table rebuilds it. It is written to a temporary file and renamed, so an
interrupted build leaves nothing half-written. Location: ``<version dir>/../.ovrecon-index/``
when writable, else ``$XDG_CACHE_HOME/ovrecon/index/``.

Each table becomes ``<table>(token TEXT PRIMARY KEY, row TEXT)`` holding the row's JSON, plus
indexed columns for the lookups the reader makes (a scene's samples, a sample's sample_data and
annotations, a scene by name).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import sqlite3
import tempfile
from pathlib import Path

from ovrecon.atomic import _FILE_MODE
from ovrecon.dataset.jsonstream import iter_json_array
from ovrecon.errors import CorruptFileError, DatasetError

log = logging.getLogger(__name__)

INDEX_FORMAT = 1
REQUIRED_TABLES = (
    "scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor",
    "sample_annotation", "instance", "category", "attribute", "visibility",
)
OPTIONAL_TABLES = ("log", "map", "lidarseg", "panoptic")
# table -> extra columns (name, JSON key) indexed for lookups
_LOOKUP_COLUMNS = {
    "scene": (("name", "name"),),
    "sample": (("scene_token", "scene_token"), ("timestamp", "timestamp")),
    "sample_data": (("sample_token", "sample_token"),),
    "sample_annotation": (("sample_token", "sample_token"),),
}
_BATCH = 20_000


def table_key(version_dir: Path) -> str:
    """Return the key of a version folder's tables: a hash of names, sizes and mtimes."""
    digest = hashlib.sha256(f"ovrecon-index-{INDEX_FORMAT}".encode())
    for path in sorted(version_dir.glob("*.json")):
        st = path.stat()
        digest.update(f"{path.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return digest.hexdigest()[:20]


def _index_dirs(version_dir: Path) -> list[Path]:
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ovrecon" / "index"
    return [version_dir.parent / ".ovrecon-index", cache]


def open_index(version_dir: Path) -> sqlite3.Connection:
    """Return a read-only connection to the index of `version_dir`, building it if needed."""
    version_dir = Path(version_dir)
    try:
        return _open_index(version_dir)
    except OSError as exc:
        if isinstance(exc, DatasetError):
            raise
        raise DatasetError(exc.filename or version_dir, f"cannot open the tables or the scene index: "
                                                        f"{exc.strerror or exc}") from None


def _open_index(version_dir: Path) -> sqlite3.Connection:
    missing = [t for t in REQUIRED_TABLES if not (version_dir / f"{t}.json").is_file()]
    if missing:
        raise DatasetError(version_dir / f"{missing[0]}.json", f"missing nuScenes table ({', '.join(missing)} absent)")
    key = table_key(version_dir)
    name = f"{version_dir.name}-{key}.sqlite"
    for folder in _index_dirs(version_dir):
        path = folder / name
        with contextlib.suppress(PermissionError):  # an unreadable cache folder is skipped
            if path.is_file():
                return _connect(path)
    for folder in _index_dirs(version_dir):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if not os.access(folder, os.W_OK):
                continue
            path = folder / name
            build_index(version_dir, path)
            for stale in folder.glob(f"{version_dir.name}-*.sqlite"):
                if stale != path:
                    with contextlib.suppress(OSError):
                        stale.unlink()
            return _connect(path)
        except DatasetError:
            raise
        except OSError:  # not writable, or a file where the folder should be: try the next one
            continue
    raise DatasetError(version_dir, "no writable folder for the scene index (tried the dataset and ~/.cache)")


def _connect(path: Path) -> sqlite3.Connection:
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, check_same_thread=False)
        con.execute("SELECT COUNT(*) FROM meta").fetchone()  # fails here, not at the first lookup
    except sqlite3.Error as exc:
        raise DatasetError(path, f"cannot read the scene index ({exc}); delete it to rebuild") from None
    con.row_factory = sqlite3.Row
    return con


def build_index(version_dir: Path, path: Path) -> None:
    """Stream every table of `version_dir` into a new sqlite file at `path` (atomically)."""
    from ovrecon.progress import progress

    log.info("indexing nuScenes tables in %s (once; reused while the tables are unchanged)", version_dir)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    con = None
    try:
        con = sqlite3.connect(tmp)
        con.execute("PRAGMA journal_mode = OFF")
        con.execute("PRAGMA synchronous = OFF")
        tables = [t for t in REQUIRED_TABLES + OPTIONAL_TABLES if (version_dir / f"{t}.json").is_file()]
        for table in progress(tables, desc="index tables", unit="table"):
            _index_table(con, table, version_dir / f"{table}.json")
        con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
        con.execute("INSERT INTO meta VALUES ('key', ?), ('version', ?)", (table_key(version_dir), version_dir.name))
        con.commit()
        con.close()
        os.chmod(tmp, _FILE_MODE)  # mkstemp made it 0600: other users of a shared dataset must read it
        os.replace(tmp, path)
    except BaseException as exc:
        if con is not None:
            with contextlib.suppress(sqlite3.Error):
                con.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, (sqlite3.Error, OSError)) and not isinstance(exc, DatasetError):
            raise DatasetError(path, f"cannot build the scene index: {' '.join(str(exc).split())}") from None
        raise


def _index_table(con: sqlite3.Connection, table: str, json_path: Path) -> None:
    lookups = _LOOKUP_COLUMNS.get(table, ())
    columns = ", ".join(["token TEXT PRIMARY KEY", "row TEXT"] + [f"{c} TEXT" for c, _ in lookups])
    con.execute(f"CREATE TABLE {table} ({columns})")
    placeholders = ", ".join("?" * (2 + len(lookups)))
    insert = f"INSERT INTO {table} VALUES ({placeholders})"
    batch = []
    for i, row in enumerate(iter_json_array(json_path)):
        batch.append(_index_values(json_path, i, row, lookups))
        if len(batch) >= _BATCH:
            _insert(con, insert, batch, json_path)
            batch = []
    _insert(con, insert, batch, json_path)
    for column, _ in lookups:
        con.execute(f"CREATE INDEX {table}_{column} ON {table} ({column})")


_SQLITE_INT = (-(2**63), 2**63 - 1)


def _index_values(json_path: Path, i: int, row, lookups) -> list:
    """Return the index columns of row `i`: its token (a string), its JSON text and its lookup values.

    A lookup value sqlite cannot hold as given (an integer beyond 64 bits, a list, an object)
    is stored as NULL, so the row is found by no lookup and the reader's own checks name it;
    a row nested too deeply to encode again is refused here, naming the file and the row.
    """
    if not isinstance(row, dict) or "token" not in row:
        raise CorruptFileError(json_path, f"row {i} is not an object with a 'token'")
    token = row["token"]
    if not isinstance(token, str):
        raise CorruptFileError(json_path, f"row {i}: field 'token': expected a string, got {type(token).__name__}")
    try:
        values = [token, json.dumps(row, separators=(",", ":"))]
    except (RecursionError, ValueError, OverflowError) as exc:
        raise CorruptFileError(json_path, f"row {token[:80]}: cannot be indexed ({type(exc).__name__}: values nested "
                                          "too deeply or too large)") from None
    for _, key in lookups:
        value = row.get(key)
        if isinstance(value, bool) or not (isinstance(value, str) or (
                isinstance(value, int) and _SQLITE_INT[0] <= value <= _SQLITE_INT[1]) or isinstance(value, float)):
            value = None
        values.append(value)
    return values


def _insert(con, sql, batch, json_path):
    try:
        con.executemany(sql, batch)
    except sqlite3.IntegrityError as exc:
        raise CorruptFileError(json_path, f"duplicate token ({exc})") from None
    except (OverflowError, sqlite3.InterfaceError) as exc:  # a value sqlite cannot bind (checked above; kept as a guard)
        raise CorruptFileError(json_path, f"a row sqlite cannot store ({type(exc).__name__}: "
                                          f"{' '.join(str(exc).split())[:120]})") from None


class TableIndex:
    """Row lookups on an index connection; rows come back as dicts."""

    def __init__(self, version_dir: Path):
        self.version_dir = Path(version_dir)
        self.con = open_index(self.version_dir)

    def get(self, table: str, token: str) -> dict:
        row = self.con.execute(f"SELECT row FROM {table} WHERE token = ?", (token,)).fetchone()
        if row is None:
            raise CorruptFileError(self.version_dir / f"{table}.json", f"no row with token '{token}'")
        return self._row(table, row[0])

    def where(self, table: str, column: str, value: str) -> list[dict]:
        rows = self.con.execute(f"SELECT row FROM {table} WHERE {column} = ?", (value,)).fetchall()
        return [self._row(table, r[0]) for r in rows]

    def all(self, table: str) -> list[dict]:
        return [self._row(table, r[0]) for r in self.con.execute(f"SELECT row FROM {table}")]

    def _row(self, table: str, text: str) -> dict:
        try:
            return json.loads(text)
        except RecursionError:  # decoded once while indexing, but deeper calls may leave less stack now
            token = text[10:60] if text.startswith('{"token":') else "?"
            raise CorruptFileError(self.version_dir / f"{table}.json", f"row {token}: values nested too deeply "
                                                                         "to decode") from None

    def count(self, table: str) -> int:
        return self.con.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]

"""The audit's files: the inputs on the time base and the kept pair geometry, as Parquet.

One file per recording and chunk of the monitor's time base (a whole number of replay blocks,
:data:`~coboguider.offline.replay.CHUNK` samples each, starting at a multiple of it, so each block is
computed exactly as a plain replay computes it). Every file carries the recording's geometry
key in its schema metadata: the SHA-256 of the input files and of every setting the geometry
depends on. A file whose key differs from the current one is stale and is recomputed.

- ``grid-NNNNN.parquet``: the traces interpolated onto the time base (``t`` s, ``q`` rad,
  ``qd`` rad/s, body ``centres`` m and ``v_body`` m/s in the robot base frame, ``missing`` and
  ``missing_kind`` (why a step's data are missing: the reason's text and kind), and the parts'
  ``rotations`` when a part is a capsule);
  a step between reading the traces and computing their geometry, removed afterwards.
- ``geometry-NNNNN.parquet``: per method, per sample and pair, the signed distance (m), the
  approach speed ``V_a`` and the robot's and the body's speeds towards each other (m/s).

Values are float64 and round-trip bit for bit.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from coboguider.core.reasons import Reason
from coboguider.monitor import PairApproach
from coboguider.offline.replay import CHUNK, METHODS, BlockGeometry, GridChunk

KEY = b"coboguider.key"
"""Schema metadata entry holding the geometry key."""
GEOMETRY_FIELDS = ("distance", "v_approach", "robot_toward", "body_toward")


def grid_path(folder: Path, index: int) -> Path:
    """The inputs-on-the-time-base file of chunk ``index``."""
    return folder / f"grid-{index:05d}.parquet"


def geometry_path(folder: Path, index: int) -> Path:
    """The kept-geometry file of chunk ``index``."""
    return folder / f"geometry-{index:05d}.parquet"


def _matrix(values: np.ndarray) -> pa.FixedSizeListArray:
    """A (T, k...) float64 array as a column of fixed-size lists of its trailing values."""
    flat = np.ascontiguousarray(values, dtype=np.float64).reshape(len(values), -1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])


def _unmatrix(column: pa.ChunkedArray, shape: tuple[int, ...]) -> np.ndarray:
    """The inverse of :func:`_matrix`: (T, *shape)."""
    flat = column.combine_chunks().flatten().to_numpy(zero_copy_only=False)
    return flat.reshape(-1, *shape)


def _reason_columns(reasons: list[Reason | None]) -> dict[str, pa.Array]:
    """Per step, why its data are missing (None: they are not) as two columns: text and kind."""
    return {
        "missing": pa.array([None if r is None else r.text for r in reasons], pa.string()),
        "missing_kind": pa.array([None if r is None else r.kind for r in reasons], pa.string()),
    }


def _reasons(table: pa.Table) -> list[Reason | None]:
    """The inverse of :func:`_reason_columns`."""
    texts, kinds = table.column("missing").to_pylist(), table.column("missing_kind").to_pylist()
    return [None if text is None else Reason(kind, text) for text, kind in zip(texts, kinds)]


def _write(table: pa.Table, path: Path, key: str) -> None:
    """Write ``table`` with ``key`` atomically: a task re-run after a lost worker, or two runs
    at once, never leaves a half-written file under the final name."""
    table = table.replace_schema_metadata({KEY: key.encode()})
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def key_of(path: Path) -> str | None:
    """The geometry key a file was written with (None: no file, or not one of ours)."""
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowInvalid):
        return None
    if "missing_kind" not in schema.names:  # written before reasons carried their kind: recomputed
        return None
    metadata = schema.metadata or {}
    value = metadata.get(KEY)
    return value.decode() if value is not None else None


def write_grid(path: Path, chunks: list[GridChunk], key: str) -> None:
    """The inputs on the time base of consecutive chunks, as one file."""
    n_bodies = chunks[0].centres.shape[1]
    t, q, qd, centres, v_body = (
        np.concatenate([getattr(c, name) for c in chunks]) for name in ("t", "q", "qd", "centres", "v_body")
    )
    columns = {
        "t": pa.array(t),
        "q": _matrix(q),
        "qd": _matrix(qd),
        "centres": _matrix(centres.reshape(len(t), n_bodies * 3)),
        "v_body": _matrix(v_body.reshape(len(t), n_bodies * 3)),
        **_reason_columns([m for c in chunks for m in c.missing]),
    }
    rotations = [c.rotations for c in chunks if c.rotations is not None]
    if len(rotations) == len(chunks):
        columns["rotations"] = _matrix(np.concatenate(rotations))
    _write(pa.table(columns), path, key)


def read_grid(path: Path, n_bodies: int) -> list[GridChunk]:
    """The chunks of a grid file, :data:`~coboguider.offline.replay.CHUNK` samples each (the last may be shorter)."""
    table = pq.read_table(path)
    t = table.column("t").to_numpy()
    q, qd = (_unmatrix(table.column(name), (6,)) for name in ("q", "qd"))
    centres, v_body = (_unmatrix(table.column(name), (n_bodies, 3)) for name in ("centres", "v_body"))
    missing = _reasons(table)
    rotations = _unmatrix(table.column("rotations"), (n_bodies, 3, 3)) if "rotations" in table.column_names else None
    return [
        GridChunk(
            t[a : a + CHUNK],
            q[a : a + CHUNK],
            qd[a : a + CHUNK],
            centres[a : a + CHUNK],
            v_body[a : a + CHUNK],
            missing[a : a + CHUNK],
            None if rotations is None else rotations[a : a + CHUNK],
        )
        for a in range(0, len(t), CHUNK)
    ]


def write_geometry(path: Path, blocks: dict[str, list[BlockGeometry]], key: str) -> None:
    """The kept geometry of consecutive blocks, for each method, as one file."""
    first = next(iter(blocks.values()))
    columns = {
        "t": pa.array(np.concatenate([g.t for g in first])),
        **_reason_columns([m for g in first for m in g.missing]),
    }
    for method, gs in blocks.items():
        for name in GEOMETRY_FIELDS:
            source = [g.distance if name == "distance" else getattr(g.approach, name) for g in gs]
            columns[f"{method}.{name}"] = _matrix(np.concatenate(source))
    _write(pa.table(columns), path, key)


def read_geometry(path: Path) -> dict[str, list[BlockGeometry]]:
    """The blocks of a geometry file per method, :data:`~coboguider.offline.replay.CHUNK` samples each."""
    table = pq.read_table(path)
    t = table.column("t").to_numpy()
    missing = _reasons(table)
    out: dict[str, list[BlockGeometry]] = {}
    for method in METHODS:
        if f"{method}.distance" not in table.column_names:
            continue
        n_pairs = table.schema.field(f"{method}.distance").type.list_size
        d, v_a, robot, body = (_unmatrix(table.column(f"{method}.{name}"), (n_pairs,)) for name in GEOMETRY_FIELDS)
        out[method] = [
            BlockGeometry(
                t[a : a + CHUNK],
                missing[a : a + CHUNK],
                d[a : a + CHUNK],
                PairApproach(v_a[a : a + CHUNK], robot[a : a + CHUNK], body[a : a + CHUNK]),
            )
            for a in range(0, len(t), CHUNK)
        ]
    return out

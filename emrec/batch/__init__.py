"""Recognition at scale: batch runs on a Dask cluster, resumable, with results as a table.

    >>> from emrec.batch import recognize_many
    >>> df = recognize_many("photos/")            # a LocalCluster, one worker per core
    >>> df[["file", "face", "emotion", "au_code_distances_roi1"]]

`recognize_many` returns a pandas DataFrame, `iter_recognize` one per completed chunk (bounded
memory), `run_batch` writes a resumable results folder (what `emrec batch` runs) and
`read_results` reads one back. The columns are described in emrec.batch.rows.

Needs the batch extra (``pip install 'emrec[batch]'``: dask[distributed], pandas, pyarrow);
nothing of it is imported until a name below is used, so `emrec` starts without it.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "recognize_many": "runner", "iter_recognize": "runner", "run_batch": "runner", "read_results": "runner",
    "collect_inputs": "runner", "dask_client": "runner", "BatchSummary": "runner", "BatchError": "store",
    "result_schema": "rows",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

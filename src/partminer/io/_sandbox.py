"""Child-process entry point: import one file with assimp and pickle the plain data to stdout.

Used by :func:`partminer.io.reader._import_isolated` for inputs that could crash the importer
(binary PLY whose size cannot be verified); a crash then kills only this process.
Run as ``python -m partminer.io._sandbox PATH``.
"""

from __future__ import annotations

import pickle
import sys


def main(path: str) -> int:
    from partminer.io.reader import _assimp, extract

    try:
        out = (True, extract(_assimp(path)))
    except Exception as e:  # noqa: BLE001 - reported to the parent, which raises the IngestError
        out = (False, str(e) or type(e).__name__)
    sys.stdout.buffer.write(pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))

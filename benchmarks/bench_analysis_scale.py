"""How the tag accuracy of the part-based analysis grows with the collection: the first N shapes
of one featurised workspace (e.g. the 2,000-car workspace of ``bench_analysis.py --speed 2000
--prepare-only``), for several N, with the held-out split of ``tag_accuracy_experiment``.

Per N it reports the rows ``x`` and ``lfd`` (1-NN), ``ours`` (1-NN, L1, in the fitted f(x)),
``ours_label`` (the fitted labeling: the tag matched to the argmax label), ``train_label``
(the same on the *training*-tagged parts: does the labeling even reproduce the tags it was
given?) and ``supervised_rf`` (a random forest on x, a reference for how far x separates the
tags). Epochs per N are given explicitly, so that larger collections are not charged 30 epochs.

    python benchmarks/bench_analysis_scale.py WS --sizes 150:8 500:4 1000:3 2000:2

Writes ``benchmarks/results/analysis_scale.json`` (one entry per N, with the command, seed,
timings and the partminer version).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "analysis_scale.json"


def run(ws_path: Path, n: int, epochs: int, seed: int) -> dict:
    import numpy as np

    from partminer import __version__
    from partminer.analysis import collect_part_data
    from partminer.config import AnalysisConfig
    from partminer.evaluation import protocols as P
    from partminer.workspace import Workspace

    ws = Workspace.open(ws_path, check_tables=False)
    data = collect_part_data(ws, shape_ids=ws.shape_ids()[:n])
    train, held = P.holdout_split(data.tags, seed)  # the split of tag_accuracy_experiment
    tags = data.tags.copy()
    tags[held] = -1
    truth, names = data.tags[held], list(data.tag_names)
    X = P._x(data)
    out = {"n_shapes": len(data.shape_ids), "n_nodes": len(data), "n_train_tags": int(len(train)),
           "n_heldout": int(len(held)), "epochs": epochs, "seed": seed, "version": __version__}
    out["x"] = float(np.mean(P._nn_predict(X, train, held, data.tags[train]) == truth))
    out["lfd"] = float(np.mean(P._nn_predict(data.features["lfd"], train, held, data.tags[train]) == truth))
    out["supervised_rf"] = P.supervised_rf_accuracy(data, train, held, seed)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = P._fit(data, tags, names, AnalysisConfig(n_epochs=epochs), seed)
    out["fit_s"] = time.perf_counter() - t0
    lab = P._model_tags(m, names)
    out["ours"] = float(np.mean(P._f_nn(m, data, train, held) == truth))
    out["ours_label"] = float(np.mean(lab[held] == truth))
    out["train_label"] = float(np.mean(lab[train] == data.tags[train]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("workspace", type=Path)
    ap.add_argument("--sizes", nargs="+", default=["150:8", "500:4", "1000:3", "2000:2"],
                    metavar="N:EPOCHS")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS)
    a = ap.parse_args(argv)
    from partminer.runinfo import atomic_write_json

    results = json.loads(a.out.read_text()) if a.out.is_file() else {}
    for item in a.sizes:
        n, ep = (int(v) for v in item.split(":"))
        res = run(a.workspace, n, ep, a.seed)
        res["command"] = " ".join(sys.argv)
        results[str(n)] = res
        print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in res.items()
                          if k != "command"}), flush=True)
        atomic_write_json(a.out, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())

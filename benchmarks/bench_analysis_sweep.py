"""Compare analysis configurations over several categories and seeds, one fit per cell.

For every (configuration, category, seed) it takes the first N shapes of the category's
featurised workspace, holds out 30% of the tagged parts by ``holdout_split(tags, seed)`` (the
split of ``tag_accuracy_experiment``), fits on the remaining tags with that seed, and scores
the one fit twice:

* on the held-out tags: ``x`` (1-NN in x, the same for every configuration), ``f`` (1-NN, L1,
  in the fitted f(x): the ``ours`` row of the paper's table) and ``label`` (the tag matched to
  a part's argmax label: ``ours_label``); the summary gives their means over categories and,
  as ``x_pooled``, ``f_pooled``, ``label_pooled``, the accuracy over all held-out parts of a
  seed together (at 500 shapes guitar holds out 7 parts and car 464);
* against the synthetic ground truth (``ground_truth_evaluation``): ``node`` (one-to-one
  node accuracy), ``purity``, ``parents`` (share of ground-truth labels with the right
  learned parent) and ``never_named`` (share of never-named parts found as clusters);
* ``parents_full_m``, ``node_full_m``: the same, with the tree (and the naming) taken from M
  of Eq. ``eqn:optm`` on every shape's final p instead of the fit's stochastic M;
* ``parents_one_to_one``, ``node_one_to_one``: the same fit's tree and labels with the
  paper's one-to-one naming (``merge_tagged=False``);
* with ``--nmi``, the NMI experiment of ``nmi_experiment`` for x and ours (three more fits,
  one per fold of test tags): ``nmi_x``, ``nmi``, and the same k-means against the ground
  truth, ``nmi_gt_x``, ``nmi_gt``.

Workspaces are those of ``bench_analysis.py`` (``WORK/ws/<category>`` with the repository
in ``WORK/synth/<category>``). Each finished cell is appended to ``OUT.jsonl`` at once, so an
interrupted sweep resumes where it stopped; the summary (means per configuration over
categories, then over seeds, with the spread over seeds) goes to ``OUT``:

    python benchmarks/bench_analysis_sweep.py --work W1 W2 --n 500 --epochs 4 --seeds 0 1 2 \\
        --configs '{"default": {}, "margin50": {"margin": 50}}' --jobs 2 --out sweep.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

HERE = Path(__file__).resolve().parent
METRICS = ("x", "f", "label", "node", "purity", "parents", "never_named", "parents_full_m",
           "node_full_m", "parents_one_to_one", "node_one_to_one", "nmi_x", "nmi",
           "nmi_gt_x", "nmi_gt", "parents_oracle_paper", "parents_oracle_conditional")
#: the held-out tag accuracies that the summary also pools over all held-out parts (``<k>_pooled``)
POOLED = ("x", "f", "label")


def run_cell(ws_path: str, synth: str, n: int, epochs: int, seed: int, overrides: dict,
             nmi: bool = False, objective: bool = False) -> dict:
    import numpy as np

    from partminer import __version__
    from partminer.analysis import collect_part_data
    from partminer.analysis.estep import m_statistics, normc
    from partminer.analysis.hierarchy import build_hierarchy
    from partminer.analysis.inputs import subset_shapes as _subset
    from partminer.analysis.nesting import node_labels
    from partminer.config import AnalysisConfig
    from partminer.evaluation import protocols as P
    from partminer.workspace import Workspace

    ws = Workspace.open(ws_path, check_tables=False)
    # keys starting with "_" are options of collect_part_data, not of AnalysisConfig
    data_opts = {k[1:]: v for k, v in overrides.items() if k.startswith("_")}
    overrides = {k: v for k, v in overrides.items() if not k.startswith("_")}
    data = collect_part_data(ws, shape_ids=ws.shape_ids()[:n], **data_opts)
    # "d_scale": D = round(d_scale x the default rule of this category's tag count)
    if "d_scale" in overrides:
        from partminer.analysis.em import MIN_DEFAULT_CLUSTERS, default_n_clusters

        scale = float(overrides.pop("d_scale"))
        d0 = default_n_clusters(len(data.tag_names), overrides.get("min_clusters", MIN_DEFAULT_CLUSTERS))
        overrides["n_clusters"] = max(2, round(scale * d0))
    train, held = P.holdout_split(data.tags, seed)
    tags = data.tags.copy()
    tags[held] = -1
    truth, names = data.tags[held], list(data.tag_names)
    # "fit_seed": the fit's random_state, when it is to differ from the split's seed (restarts)
    fit_seed = int(overrides.pop("fit_seed", seed))
    # "delta_within": bench_nmi.within_shape_delta's experiment (δ within a shape, session 26)
    from bench_nmi import within_shape_delta

    within = overrides.pop("delta_within", None)
    t0 = time.perf_counter()
    with warnings.catch_warnings(), within_shape_delta(within):
        warnings.simplefilter("ignore")
        model = P._fit(data, tags, names, AnalysisConfig(n_epochs=epochs).replace(**overrides), fit_seed)
    fit_s = time.perf_counter() - t0
    gt = P.ground_truth_labels(ws, data, synth)
    g = P.ground_truth_evaluation(ws, data, model, gt=gt)
    # the fitted model's labeling of the held-out tags (before the re-namings below, which
    # replace the model's hierarchy and labels; until session 10 this was taken after them)
    label_acc = float(np.mean(P._model_tags(model, names)[held] == truth))
    # the same fit's tree from M of Eq. eqn:optm on every shape's final p, instead of the
    # stochastic M (which with η = 0.5 mostly reflects the last batches)
    # (the conditional rule counts the nodes the fit saw, as fit does: fragments out)
    keep = np.flatnonzero(~model._fragments(data.parent, data.features))
    _, fit_shape, fit_parent, _ = _subset({}, data.shape_index, data.parent, tags, keep)

    def retree(m_bar, merge):
        cond = model.hierarchy_rule == "conditional"
        model.hierarchy_, model.cluster_to_label_, model.tag_map_ = build_hierarchy(
            normc(m_bar, model.eps), model.labels_cluster_[keep] if cond else model.labels_cluster_,
            tags[keep] if cond else tags, model.tag_names_,
            root_weight=model.root_weight, merge_tagged=merge, m_bar=m_bar,
            rule=model.hierarchy_rule, node_parent=fit_parent, node_shape=fit_shape,
            tree_exclude=model._tree_excluded(fit_parent) if cond else None)
        model.nest_outer_ = None  # these variants of the tree leave the nesting split out
        model.position_splits_ = None  # ... and the position split
        model.labels_ = node_labels(model.labels_cluster_, data.parent, model.cluster_to_label_)
        return P.ground_truth_evaluation(ws, data, model, gt=gt)

    # the same fit named one-to-one (merge_tagged=False, the paper's linear assignment)
    g_one = retree(model.m_bar_, False)
    pf = np.concatenate([np.where(data.parent[:, None] < 0, 1.0, 0.0), model.proba_], 1)
    g_full = retree(m_statistics(pf, data.parent), model.merge_tagged)
    extra = {}
    if objective:  # Eq. eq:EMobj at the final parameters and p on all nodes, S pairs drawn
        # by one fixed seed: comparable between fits of one cell's data (restarts)
        extra["objective_final"] = model.objective(data.features, data.shape_index, data.parent,
                                                   tags, proba=model.proba_, seed=0)
    if nmi:  # Table tab:embedeva for x and ours (three more fits: one per fold of test tags)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = P.nmi_experiment(data, AnalysisConfig(n_epochs=epochs).replace(**overrides), seed,
                                 rows=("x", "ours"), gt_label=gt[0])
        extra.update({"nmi_x": r["x"], "nmi": r["ours"], "nmi_gt_x": r["ground_truth"]["x"],
                      "nmi_gt": r["ground_truth"]["ours"]})
    return {
        "n_shapes": len(data.shape_ids), "n_nodes": len(data), "n_heldout": int(len(held)),
        "x": float(np.mean(P._nn_predict(P._x(data), train, held, data.tags[train]) == truth)),
        "f": float(np.mean(P._f_nn(model, data, train, held) == truth)),
        "label": label_acc,
        "node": g["node_accuracy"], "purity": g["node_purity"], "parents": g["parent_recovery"],
        "never_named": g["never_named_found"], "parents_full_m": g_full["parent_recovery"],
        "node_full_m": g_full["node_accuracy"], "parents_one_to_one": g_one["parent_recovery"],
        "node_one_to_one": g_one["node_accuracy"],
        # right parents of the tree step alone, from the ground-truth labels
        "parents_oracle_paper": g["parent_recovery_oracle"]["1"],
        "parents_oracle_conditional": g["parent_recovery_oracle"]["conditional"],
        "n_labels": g["n_learned_labels"],
        "n_gt_labels": g["n_gt_labels"], "wrong_parents": g["wrong_parents"], "fit_s": fit_s,
        "n_clusters": int(model.n_clusters_), "fit_seed": fit_seed,
        # the last epoch's terms (with --objective, "objective_final" below)
        "objective": {k: model.history_[-1][k] for k in ("total", "Ec", "Es", "Ed", "Em", "H")},
        "n_clusters_scores": getattr(model, "n_clusters_scores_", None),
        "version": __version__, **extra,
    }


def categories(work_dirs) -> dict[str, tuple[str, str]]:
    found = {}
    for w in work_dirs:
        for ws in sorted((Path(w) / "ws").iterdir()):
            synth = Path(w) / "synth" / ws.name
            if (ws / "manifest.json").is_file() and synth.is_dir():
                found[ws.name] = (str(ws), str(synth))
    return found


def summarise(rows: list[dict]) -> dict:
    import numpy as np

    def spread(per_seed):
        return {"mean": float(np.mean(per_seed)), "min": min(per_seed), "max": max(per_seed),
                "per_seed": per_seed}

    out = {}
    for name in sorted({r["config"] for r in rows}):
        mine = [r for r in rows if r["config"] == name]
        seeds = sorted({r["seed"] for r in mine})
        cats = sorted({r["category"] for r in mine})
        entry = {"seeds": seeds, "categories": cats}
        for k in (*METRICS, *(f"{p}_pooled" for p in POOLED)):
            base = k.removesuffix("_pooled")
            per_seed = []
            for s in seeds:
                v = [r for r in mine if r["seed"] == s and base in r and r[base] == r[base]]
                if len(v) != len(cats):  # a seed counts only once every category has it
                    continue
                if k == base:
                    per_seed.append(float(np.mean([r[k] for r in v])))
                else:  # pooled over every held-out part: the mean over categories weighs
                    # guitar's 7 held-out parts as much as car's 464
                    n = sum(r["n_heldout"] for r in v)
                    per_seed.append(float(sum(r[base] * r["n_heldout"] for r in v) / n) if n else float("nan"))
            if per_seed:
                entry[k] = spread(per_seed)
        out[name] = entry
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", nargs="+", required=True, help="bench_analysis.py work directories")
    ap.add_argument("--categories", nargs="*", default=None, help="default: every workspace found")
    ap.add_argument("--n", type=int, default=500, help="first N shapes of each workspace")
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--configs", default='{"default": {}}',
                    help="JSON {name: AnalysisConfig overrides}; a key with a leading '_' "
                         "is an option of collect_part_data, e.g. {\"_whole_as_root\": true}; "
                         "\"d_scale\": S sets D to S times the default rule of each category; "
                         "\"fit_seed\": K fits with random_state K on seed's split")
    ap.add_argument("--nmi", action="store_true",
                    help="also the NMI experiment (x and ours; three more fits per cell)")
    ap.add_argument("--objective", action="store_true",
                    help="also Eq. eq:EMobj of each fit on all its nodes (objective_final; restarts)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    configs = json.loads(a.configs)
    cats = categories(a.work)
    if a.categories:
        missing = sorted(set(a.categories) - set(cats))
        if missing:
            ap.error(f"no workspace with a synthetic repository for {missing} under {a.work}")
        cats = {c: cats[c] for c in a.categories}
    from partminer.runinfo import atomic_write_json

    a.out.parent.mkdir(parents=True, exist_ok=True)
    log = a.out.with_suffix(".jsonl")
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()] if log.is_file() else []
    done = {(r["config"], r["category"], r["seed"]) for r in rows}
    todo = [(c, cat, s) for c in configs for s in a.seeds for cat in cats if (c, cat, s) not in done]
    print(f"{len(todo)} cells to run, {len(done)} already in {log}", flush=True)
    with ProcessPoolExecutor(max_workers=max(1, a.jobs)) as pool:
        futs = {pool.submit(run_cell, *cats[cat], a.n, a.epochs, s, configs[c], a.nmi, a.objective): (c, cat, s)
                for c, cat, s in todo}
        for i, fut in enumerate(as_completed(futs), 1):
            c, cat, s = futs[fut]
            try:
                res = fut.result()
            except Exception as e:  # one failed cell must not lose the sweep
                print(f"[{i}/{len(todo)}] {c} {cat} seed {s}: FAILED {type(e).__name__}: {e}", flush=True)
                continue
            row = {"config": c, "overrides": configs[c], "category": cat, "seed": s,
                   "n": a.n, "epochs": a.epochs, **res}
            rows.append(row)
            with log.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
            print(f"[{i}/{len(todo)}] {c} {cat} seed {s}: " + " ".join(
                f"{k}={res[k]:.3f}" for k in METRICS if k in res) + f" ({res['fit_s']:.0f} s)",
                flush=True)
    summary = {"command": " ".join(sys.argv), "configs": configs, "n": a.n, "epochs": a.epochs,
               "summary": summarise(rows), "rows": rows}
    atomic_write_json(a.out, summary)
    for name, e in summary["summary"].items():
        print(name, " ".join(f"{k}={e[k]['mean']:.3f}[{e[k]['min']:.3f},{e[k]['max']:.3f}]"
                             for k in (*METRICS, *(f"{p}_pooled" for p in POOLED)) if k in e))
    return 0


if __name__ == "__main__":
    sys.exit(main())

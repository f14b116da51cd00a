"""Tests of partminer.workspace: layout, tables, arrays, ingest (skip, resume after a kill,
rejections), the CLI (ingest, tags suggest/apply) and a Dask-cluster ingest equal to the serial one.

Model files are written with partminer.io.write_glb (exact expected values) or are real Kenney car
kit GLBs (CC0) copied to tests/data/kenney; every read goes through the real reader.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import partminer.io as pio
from partminer.cli import app
from partminer.errors import IngestError, WorkspaceError
from partminer.tags import TagDictionary
from partminer.workspace import NODE_COLUMNS, SHAPE_COLUMNS, Workspace, ingest

from .conftest import boxes_shape

KENNEY = Path(__file__).parent / "data" / "kenney"
SEDAN_ID = "ed18595661e4ab31"


def toy_file(folder: Path, i: int, name: str | None = None) -> Path:
    """A two-box shape 'toy > Wheel_FL, Door.001'; box 2 shifted by i so each file differs."""
    s = boxes_shape([((0, 0, 0), (1, 1, 1)), ((2 + i, 0, 0), (3 + i, 1, 1))], [-1, 0, 0],
                    ["toy", "Wheel_FL", "Door.001"], [1, 2])
    p = folder / (name or f"toy{i}.glb")
    p.parent.mkdir(parents=True, exist_ok=True)
    pio.write_glb(s, p)
    return p


@pytest.fixture
def models(tmp_path) -> Path:
    d = tmp_path / "models"
    toy_file(d, 0)
    toy_file(d / "sub", 1)
    shutil.copy(KENNEY / "sedan-sports.glb", d / "sedan-sports.glb")
    (d / "notes.txt").write_text("not a model")  # unknown extension inside a folder: ignored
    return d


# ---------------------------------------------------------------------------- workspace basics
def test_create_open_errors(tmp_path):
    with pytest.raises(WorkspaceError, match="not a partminer workspace .no manifest.json."):
        Workspace.open(tmp_path)
    ws = Workspace.create(tmp_path / "ws", "car")
    assert ws.category == "car" and ws.shape_ids() == [] and len(ws.shapes_table()) == 0
    assert list(ws.shapes_table().columns) == SHAPE_COLUMNS
    assert list(ws.nodes_table().columns) == NODE_COLUMNS
    with pytest.raises(WorkspaceError, match="a workspace already exists here"):
        Workspace.create(tmp_path / "ws", "car")
    with pytest.raises(WorkspaceError, match="holds category 'car', not 'chair'"):
        Workspace.create(tmp_path / "ws", "chair", exist_ok=True)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(WorkspaceError, match="not empty and is not a partminer workspace"):
        Workspace.create(tmp_path / "full", "car")
    m = json.loads((tmp_path / "ws" / "manifest.json").read_text())
    assert m["format"] == "partminer-workspace" and m["category"] == "car"


def test_arrays_and_models(tmp_path):
    ws = Workspace.create(tmp_path / "ws", "car")
    a = np.arange(6).reshape(2, 3)
    assert not ws.has_arrays("features", "abc")
    ws.save_arrays("features", "abc", x=a, y=np.ones(2))
    assert ws.has_arrays("features", "abc")
    got = ws.load_arrays("features", "abc")
    assert sorted(got) == ["x", "y"] and (got["x"] == a).all()
    with pytest.raises(WorkspaceError, match="no 'features' arrays for shape 'zzz'"):
        ws.load_arrays("features", "zzz")
    with pytest.raises(WorkspaceError, match="stage name '../x'"):
        ws.save_arrays("../x", "abc", x=a)
    assert ws.model_dir("analysis") == ws.path / "models" / "analysis"
    assert ws.model_dir("analysis").is_dir()


# ---------------------------------------------------------------------------- ingest
def test_ingest_tables_exact(models, tmp_path):
    rep = ingest([models], tmp_path / "ws", jobs=1, category="car", progress=False)
    assert len(rep.ingested) == 3 and rep.skipped == [] and rep.rejected == []
    assert rep.n_faces == 24 + 24 + 2075
    ws = Workspace.open(tmp_path / "ws")
    toy0 = pio.read(models / "toy0.glb")
    assert ws.shape_ids() == sorted([toy0.id, pio.read(models / "sub" / "toy1.glb").id, SEDAN_ID])

    shapes = ws.shapes_table().set_index("shape_id")
    row = shapes.loc[toy0.id]
    assert row["source"] == str((models / "toy0.glb").resolve())
    assert (row["format"], row["n_faces"], row["n_vertices"], row["n_nodes"], row["n_components"],
            row["max_depth"], row["n_named_nodes"]) == ("glb", 24, 16, 3, 2, 1, 3)
    assert row["area"] == pytest.approx(12 / 11)  # two unit boxes; bbox diagonal sqrt(11) -> 1
    sedan = shapes.loc[SEDAN_ID]
    assert (sedan["n_faces"], sedan["n_nodes"], sedan["n_components"]) == (2075, 7, 8)

    nodes = ws.nodes_table()
    t0 = nodes[nodes.shape_id == toy0.id]
    assert t0["node"].tolist() == [0, 1, 2]
    assert t0["parent"].tolist() == [-1, 0, 0]
    assert t0["raw_name"].tolist() == ["toy", "Wheel_FL", "Door.001"]
    assert t0["norm_name"].tolist() == ["toy", "wheel fl", "door"]
    assert t0["depth"].tolist() == [0, 1, 1]
    assert t0["n_faces"].tolist() == [24, 12, 12]
    assert t0["n_own_faces"].tolist() == [0, 12, 12]
    assert np.allclose(t0["area"].to_numpy(), [12 / 11, 6 / 11, 6 / 11])
    assert t0["tag"].tolist() == [None, None, None]
    s = nodes[nodes.shape_id == SEDAN_ID]
    assert s["raw_name"].tolist() == [None, "wheel-back-right", "body", "spoiler", "wheel-back-left",
                                      "wheel-front-left", "wheel-front-right"]
    assert s["parent"].tolist() == [-1, 0, 0, 2, 0, 0, 0]
    assert s["n_faces"].tolist() == [2075, 332, 747, 48, 332, 332, 332]

    m = json.loads((ws.path / "manifest.json").read_text())
    assert m["sources"][str((models / "toy0.glb").resolve())].startswith(toy0.id)
    assert m["config"] == {"up_axis": "auto", "weld_tolerance": 1e-5, "max_faces": 2_000_000}
    run = json.loads((ws.path / "run_ingest.json").read_text())
    assert run["stage"] == "ingest" and run["report"]["ingested"] == 3


def test_load_shape_equals_reader(models, tmp_path):
    ingest([models], tmp_path / "ws", jobs=1, category="car", progress=False)
    ws = Workspace.open(tmp_path / "ws")
    ref = pio.read(models / "sedan-sports.glb")
    got = ws.load_shape(SEDAN_ID)
    assert got.id == SEDAN_ID and got.category == "car" and got.source == str(
        (models / "sedan-sports.glb").resolve())
    assert np.array_equal(got.mesh.vertices, ref.mesh.vertices)
    assert np.array_equal(got.mesh.faces, ref.mesh.faces) and got.mesh.faces.dtype == np.int64
    assert np.array_equal(got.mesh.face_cc, ref.mesh.face_cc)
    assert np.array_equal(got.graph.parent, ref.graph.parent)
    assert np.array_equal(got.graph.face_node, ref.graph.face_node)
    assert list(got.graph.name) == list(ref.graph.name)
    assert got.meta["to_file"] == ref.meta["to_file"]
    got.validate()
    with pytest.raises(WorkspaceError, match="no shape 'ffffffffffffffff'"):
        ws.load_shape("ffffffffffffffff")


def test_rerun_skips_and_changes(models, tmp_path):
    ingest([models], tmp_path / "ws", jobs=1, category="car", progress=False)
    rep = ingest([models], tmp_path / "ws", jobs=1, progress=False)
    assert rep.ingested == [] and len(rep.skipped) == 3
    # a changed file is read again (new content -> new id); the old shape stays stored
    toy_file(models, 5, name="toy0.glb")
    rep = ingest([models], tmp_path / "ws", jobs=1, progress=False)
    assert len(rep.ingested) == 1 and len(rep.skipped) == 2
    assert len(Workspace.open(tmp_path / "ws").shape_ids()) == 4
    # a copy of a stored file is a duplicate, not a new shape
    shutil.copy(models / "sedan-sports.glb", models / "copy.glb")
    rep = ingest([models], tmp_path / "ws", jobs=1, progress=False)
    assert rep.ingested == [] and len(rep.skipped) == 3
    assert rep.duplicates == [{"path": str((models / "copy.glb").resolve()),
                               "same_as": str((models / "sedan-sports.glb").resolve())}]
    # another ingest config re-reads what was stored with the old one
    from partminer.config import IngestConfig

    rep = ingest([models / "sub"], tmp_path / "ws", jobs=1, config=IngestConfig(up_axis="+z"),
                 progress=False)
    assert len(rep.ingested) == 1 and rep.skipped == []


def test_bad_files_are_listed_and_ingest_carries_on(models, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    data = (models / "toy0.glb").read_bytes()
    (bad / "truncated.glb").write_bytes(data[: len(data) // 2])
    (bad / "empty.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")  # vertices, no faces
    (bad / "model.xyz").write_text("1 2 3")
    paths = [models, bad / "truncated.glb", bad / "empty.obj", bad / "model.xyz", bad / "missing.glb"]
    rep = ingest(paths, tmp_path / "ws", jobs=1, category="car", progress=False)
    assert len(rep.ingested) == 3
    kinds = {Path(r["path"]).name: r["kind"] for r in rep.rejected}
    assert kinds == {"truncated.glb": "corrupt", "empty.obj": "no-geometry",
                     "model.xyz": "unsupported-format", "missing.glb": "missing"}
    for r in rep.rejected:
        assert r["reason"].startswith(r["path"]), r  # the message names the file
    ws = Workspace.open(tmp_path / "ws")
    assert [Path(r["path"]).name for r in ws.rejected()] == [
        "empty.obj", "missing.glb", "model.xyz", "truncated.glb"]
    # a fixed file leaves the rejection list
    shutil.copy(models / "sub" / "toy1.glb", bad / "truncated.glb")
    ingest([bad / "truncated.glb"], ws, jobs=1, progress=False)
    assert "truncated.glb" not in [Path(r["path"]).name for r in Workspace.open(ws.path).rejected()]
    with pytest.raises(IngestError, match="empty.obj"):
        ingest([bad / "empty.obj"], ws, jobs=1, strict=True, progress=False)


def test_pool_ingest_equals_serial(models, tmp_path):
    ingest([models], tmp_path / "a", jobs=1, category="car", progress=False)
    ingest([models], tmp_path / "b", jobs=2, category="car", progress=False)
    assert_same_workspace(tmp_path / "a", tmp_path / "b")


def assert_same_workspace(pa: Path, pb: Path):
    a, b = Workspace.open(pa), Workspace.open(pb)
    assert a.shape_ids() == b.shape_ids() and a.shape_ids()
    pd.testing.assert_frame_equal(a.shapes_table(), b.shapes_table())
    pd.testing.assert_frame_equal(a.nodes_table(), b.nodes_table())
    for sid in a.shape_ids():
        x, y = a.load_arrays("mesh", sid), b.load_arrays("mesh", sid)
        assert sorted(x) == sorted(y)
        for k in x:
            assert np.array_equal(x[k], y[k]), (sid, k)
    assert a.manifest["sources"] == b.manifest["sources"]


# ---------------------------------------------------------------------------- interruption
def test_simulated_crash_leaves_a_consistent_workspace(models, tmp_path):
    rep = ingest([models], tmp_path / "ws", jobs=1, category="car", progress=False)
    ws_path = tmp_path / "ws"
    # a crash after the arrays of a shape but before its record, a half-written temporary, and
    # tables that missed the last shapes
    orphan = ws_path / "arrays" / "mesh" / "0123456789abcdef.npz"
    orphan.write_bytes(b"half")
    (ws_path / "records" / ".0123456789abcdef.json.x1.tmp").write_text("{")
    gone = rep.ingested[0]
    t = pd.read_parquet(ws_path / "shapes.parquet")
    t[t.shape_id != gone].to_parquet(ws_path / "shapes.parquet", index=False)
    ws = Workspace.open(ws_path)  # rebuilds the stale tables
    assert ws.shapes_table()["shape_id"].tolist() == ws.shape_ids()
    assert len(ws.shape_ids()) == 3 and "0123456789abcdef" not in ws.shape_ids()
    rep = ingest([models], ws, jobs=1, progress=False)
    assert rep.ingested == [] and len(rep.skipped) == 3
    assert not (ws_path / "records" / ".0123456789abcdef.json.x1.tmp").exists()
    # arrays cut short (power loss after the record was written): the shape is read again
    p = ws_path / "arrays" / "mesh" / f"{SEDAN_ID}.npz"
    p.write_bytes(p.read_bytes()[:100])
    rep = ingest([models], ws, jobs=1, progress=False)
    assert rep.ingested == [SEDAN_ID] and len(rep.skipped) == 2
    Workspace.open(ws_path).load_shape(SEDAN_ID).validate()


def test_npz_bytes_deterministic_and_loadable():
    import io

    from partminer.workspace import npz_bytes

    a = {"x": np.arange(12, dtype=np.int32).reshape(4, 3), "s": np.array('["a", null]')}
    b1, b2 = npz_bytes(**a), npz_bytes(**a)
    assert b1 == b2
    with np.load(io.BytesIO(b1), allow_pickle=False) as z:
        assert sorted(z.files) == ["s", "x"]
        assert np.array_equal(z["x"], a["x"]) and z["x"].dtype == np.int32
        assert json.loads(str(z["s"])) == ["a", None]


_SLOW_INGEST = textwrap.dedent("""
    import sys, time
    import partminer.io as pio
    orig = pio.read
    def slow(*a, **k):
        time.sleep(0.3)
        return orig(*a, **k)
    pio.read = slow
    from partminer.workspace import ingest
    ingest([sys.argv[1]], sys.argv[2], jobs=1, category="toy", progress=False)
""")


def test_killed_ingest_loses_nothing_and_resumes(tmp_path):
    src = tmp_path / "src"
    for i in range(10):
        toy_file(src, i)
    ws_path = tmp_path / "ws"
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_INGEST, str(src), str(ws_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            rec = ws_path / "records"
            if rec.is_dir() and len([p for p in rec.iterdir() if p.suffix == ".json"]) >= 3:
                break
            if proc.poll() is not None:
                pytest.fail(f"ingest ended before the kill: {proc.stderr.read().decode()}")
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    ws = Workspace.open(ws_path)
    stored = ws.shape_ids()
    assert 3 <= len(stored) < 10
    assert ws.shapes_table()["shape_id"].tolist() == stored
    for sid in stored:  # every stored shape is complete
        ws.load_shape(sid).validate()
    rep = ingest([src], ws, jobs=1, progress=False)
    assert len(rep.skipped) == len(stored) and len(rep.ingested) == 10 - len(stored)
    assert len(Workspace.open(ws_path).shape_ids()) == 10


# ---------------------------------------------------------------------------- tags on a workspace
def test_apply_tags_survives_reingest(models, tmp_path):
    from partminer.tags import apply_tags

    ingest([models], tmp_path / "ws", jobs=1, category="car", progress=False)
    ws = Workspace.open(tmp_path / "ws")
    d = TagDictionary({"wheel": ["wheel", "wheels"], "door": [], "spoiler": [], "body": []},
                      category="car")
    apply_tags(ws, d)
    nodes = Workspace.open(ws.path).nodes_table()
    s = nodes[nodes.shape_id == SEDAN_ID]
    assert s["tag"].tolist() == [None, "wheel", "body", "spoiler", "wheel", "wheel", "wheel"]
    toy = nodes[nodes.raw_name == "Door.001"]
    assert toy["tag"].tolist() == ["door", "door"]
    toy_file(models, 7)
    ingest([models], ws, jobs=1, progress=False)  # tables rebuilt: tags re-derived
    nodes = Workspace.open(ws.path).nodes_table()
    assert nodes[nodes.raw_name == "Wheel_FL"]["tag"].tolist() == ["wheel"] * 3
    bad = nodes.iloc[1:]
    with pytest.raises(WorkspaceError, match="must keep the rows"):
        ws.write_nodes_table(bad)


# ---------------------------------------------------------------------------- CLI
def test_cli_ingest_json_and_exit_status(models, tmp_path):
    runner = CliRunner()
    ws = tmp_path / "ws"
    r = runner.invoke(app, ["ingest", str(models), str(tmp_path / "nope.glb"), "-c", "car",
                            "-w", str(ws), "-j", "1", "--json", "-q"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["ingested"] == 3 and d["skipped"] == 0 and d["faces"] == 2123
    assert d["rejected"] == [{"path": str(tmp_path / "nope.glb"),
                              "reason": f"{tmp_path / 'nope.glb'}: no such file or folder",
                              "kind": "missing"}]
    r = runner.invoke(app, ["ingest", str(models), "-w", str(ws), "-j", "1", "--json", "-q"])
    assert r.exit_code == 0 and json.loads(r.stdout)["skipped"] == 3
    (tmp_path / "bad.glb").write_bytes(b"glTF\x02\x00\x00\x00")
    r = runner.invoke(app, ["ingest", str(tmp_path / "bad.glb"), "-w", str(ws), "-j", "1", "-q"])
    assert r.exit_code == 1  # nothing ingested
    assert "rejected [corrupt]" in r.stdout
    r = runner.invoke(app, ["ingest", str(models), str(tmp_path / "bad.glb"), "-w", str(ws),
                            "-j", "1", "-q", "--strict"])
    assert r.exit_code == 1 and "bad.glb" in r.stderr
    r = runner.invoke(app, ["ingest", str(models), "-w", str(ws), "-c", "chair", "-q"])
    assert r.exit_code == 2 and "holds category 'car', not 'chair'" in r.stderr
    r = runner.invoke(app, ["ingest", str(models), "-w", str(tmp_path / "new"), "-q"])
    assert r.exit_code == 2 and "give --category" in r.stderr


def test_cli_tags_suggest_and_apply(models, tmp_path):
    runner = CliRunner()
    ws = tmp_path / "ws"
    toy_file(models, 3)
    r = runner.invoke(app, ["ingest", str(models), "-c", "car", "-w", str(ws), "-j", "1", "-q"])
    assert r.exit_code == 0, r.output
    out = tmp_path / "tags.yaml"
    r = runner.invoke(app, ["tags", "suggest", str(ws), "-o", str(out)])
    assert r.exit_code == 0, r.output
    d = TagDictionary.from_yaml(out)
    # 3 toy shapes have Wheel_FL and Door.001; the sedan has wheels too (4 shapes)
    assert d.counts == {} and list(d.tags)[:3] == ["wheel", "door", "toy"]
    text = out.read_text()
    assert "# 100.0% of shapes (4 of 4)" in text and "# 75.0% of shapes (3 of 4)" in text
    assert (tmp_path / "run_tags_suggest.json").is_file()
    r = runner.invoke(app, ["tags", "suggest", str(ws)])
    assert r.exit_code == 0 and r.stdout.startswith("# suggested by partminer")
    r = runner.invoke(app, ["tags", "apply", str(ws), str(out)])
    assert r.exit_code == 0, r.output
    assert "wheel" in r.stdout and "100.0" in r.stdout
    nodes = Workspace.open(ws).nodes_table()
    assert nodes[nodes.raw_name == "Door.001"]["tag"].tolist() == ["door"] * 3
    assert json.loads((ws / "run_tags.json").read_text())["frequency"]["wheel"] == 100.0
    assert TagDictionary.from_yaml(ws / "tags.yaml") == d
    r = runner.invoke(app, ["tags", "apply", str(ws), str(tmp_path / "none.yaml")])
    assert r.exit_code == 2 and "tag dictionary file not found" in r.stderr


# ---------------------------------------------------------------------------- Dask
def test_dask_cluster_ingest_equals_in_process(tmp_path):
    distributed = pytest.importorskip("distributed")
    src = tmp_path / "src"
    for i in range(3):
        toy_file(src, i)
    for f in ["sedan-sports.glb", "wheel-default.glb", "debris-door.glb", "cone.glb"]:
        shutil.copy(KENNEY / f, src / f)
    (src / "broken.glb").write_bytes(b"glTF\x02\x00\x00\x00")
    ingest([src], tmp_path / "serial", jobs=1, category="car", progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        rep = ingest([src], tmp_path / "dask", scheduler=cluster.scheduler_address,
                     category="car", progress=False)
        with distributed.Client(cluster.scheduler_address) as c:
            n_workers = len(c.scheduler_info()["workers"])
    assert n_workers == 2
    assert len(rep.ingested) == 7 and [Path(r["path"]).name for r in rep.rejected] == ["broken.glb"]
    assert_same_workspace(tmp_path / "serial", tmp_path / "dask")
    assert Workspace.open(tmp_path / "serial").rejected() == Workspace.open(tmp_path / "dask").rejected()


def test_second_ingest_is_refused_while_one_runs(models, tmp_path):
    from partminer.workspace import _Lock

    ws = Workspace.create(tmp_path / "ws", "car")
    with _Lock(ws.path / ".lock"), pytest.raises(
        WorkspaceError, match="another ingest is writing to this workspace .pid"
    ):
        ingest([models], ws, jobs=1, progress=False)
    assert len(ingest([models], ws, jobs=1, progress=False).ingested) == 3


def test_extra_node_columns_survive_a_rebuild(models, tmp_path):
    ingest([models], tmp_path / "ws", jobs=1, category="car", progress=False)
    ws = Workspace.open(tmp_path / "ws")
    nodes = ws.nodes_table()
    nodes["label"] = np.arange(len(nodes))
    ws.write_nodes_table(nodes)
    toy_file(models, 9)
    ingest([models], ws, jobs=1, progress=False)
    new = Workspace.open(ws.path).nodes_table()
    old_rows = new.merge(nodes[["shape_id", "node", "label"]], on=["shape_id", "node"],
                         suffixes=("", "_before"))
    assert len(old_rows) == len(nodes) and (old_rows["label"] == old_rows["label_before"]).all()
    assert new["label"].isna().sum() == 3  # the new shape's three nodes have no label yet


def test_open_without_table_check_reads_no_table(models, tmp_path):
    ingest([models], tmp_path / "ws", category="car", jobs=1, progress=False)
    wsp = tmp_path / "ws"
    sid = Workspace.open(wsp).shape_ids()[0]
    (wsp / "nodes.parquet").rename(wsp / "nodes.moved")
    w2 = Workspace.open(wsp, check_tables=False)  # a worker's view: one shape's files only
    assert not (wsp / "nodes.parquet").exists()
    assert w2.load_shape(sid).graph.n_nodes >= 1
    Workspace.open(wsp)  # the default check rebuilds the missing table
    assert (wsp / "nodes.parquet").is_file()

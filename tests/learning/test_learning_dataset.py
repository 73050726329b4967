"""DCAG dataset: sampling over the envelope, CRTO labels, chunk determinism, Parquet files."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from _learning_ref import exhaustive_labeller

from aoaswarm.core.angles import wrap_2pi, wrap_pi
from aoaswarm.dynamics.constraints import pair_distances
from aoaswarm.learning.dataset import (
    DatasetConfig,
    HeadingDataset,
    assemble_chunks,
    chunk_rng,
    crto_labeller,
    default_context,
    generate_chunk,
    generate_dataset,
    sample_configurations,
)

CTX = default_context()


def test_default_context_is_the_simulator_presets():
    from aoaswarm.sim import preset

    for name in ("paper-2uav", "paper-3uav"):
        assert preset(name).planning_context() == CTX


def test_configurations_respect_the_envelope_and_anti_collision():
    rng = np.random.default_rng(0)
    c = CTX.constraints
    pos, head = sample_configurations(3000, 3, c, rng, cluster_fraction=0.5)
    r = np.hypot(pos[..., 0], pos[..., 1])
    assert pos.shape == (3000, 3, 2) and head.shape == (3000, 3)
    assert r.min() >= c.r_low and r.max() <= c.r_high
    assert pair_distances(pos).min() >= c.c_low
    assert np.all((head > -np.pi) & (head <= np.pi))
    # all bearings and headings are drawn: each quadrant holds about a quarter (binomial,
    # n = 9000, p = 1/4: sd 41, so +-250 is > 6 sd)
    phi = np.arctan2(-pos[..., 1], -pos[..., 0]).ravel()
    for a in (phi, head.ravel()):
        counts = np.histogram(a, bins=4, range=(-np.pi, np.pi))[0]
        assert np.all(np.abs(counts - 2250) < 250)
    # log-uniform ranges: P(r < 2 R_l) = ln 2 / ln 20 = 0.231 for the spread half
    assert 0.15 < np.mean(r < 2 * c.r_low) < 0.35


def test_chunk_rng_is_the_spawned_child_for_any_spawn_count():
    want = np.random.default_rng(np.random.SeedSequence(7).spawn(5)[3]).random(4)
    np.testing.assert_array_equal(chunk_rng(7, 3).random(4), want)


def test_chunks_in_any_order_equal_the_serial_dataset():
    cfg = DatasetConfig(n_uavs=2, n_samples=50, seed=5, chunk_size=16, spot_check=4)
    ref = generate_dataset(cfg, CTX)
    chunks = [generate_chunk(i, cfg, CTX) for i in (3, 1, 0, 2)]
    ds = assemble_chunks(chunks, cfg, CTX)
    assert ds.n_configs == 50 and [
        len(c.positions) for c in sorted(chunks, key=lambda c: c.index)
    ] == [16, 16, 16, 2]
    assert ds.data_hash() == ref.data_hash()
    assert generate_dataset(cfg, CTX).data_hash() == ref.data_hash()
    other = generate_dataset(DatasetConfig(n_uavs=2, n_samples=50, seed=6, chunk_size=16), CTX)
    assert other.data_hash() != ref.data_hash()
    with pytest.raises(ValueError, match=r"chunks 0\.\.3"):
        assemble_chunks(chunks[:3], cfg, CTX)


def test_labels_are_crto_optimal_on_the_grid():
    """The fast (one-step, ``safety=False``) CRTO labels equal a brute-force search of the
    joint grid (and the spot check in the metadata says so); the safe labels:
    ``test_safe_labels.py``."""
    cfg = DatasetConfig(n_uavs=2, n_samples=60, seed=3, chunk_size=60, spot_check=10, safety=False)
    ds = generate_dataset(cfg, CTX)
    best, val, _ = exhaustive_labeller(ds.positions, ds.headings, ds.estimates, CTX)
    same = np.all(np.abs(wrap_pi(best - ds.labels)) < 1e-9, axis=-1)
    assert same.mean() >= 0.95
    np.testing.assert_allclose(ds.values[same], val[same], rtol=1e-9)
    assert ds.metadata["spot_check"]["n"] == 10
    assert ds.metadata["spot_check"]["agreement"] >= 0.9
    turn = np.abs(wrap_pi(ds.labels - ds.headings))
    assert turn.max() <= CTX.constraints.u_max + 1e-12


def test_a_stand_in_labeller_can_be_injected():
    cfg = DatasetConfig(n_uavs=2, n_samples=8, seed=0, chunk_size=8, spot_check=0)

    def keep(positions, headings, estimate, context, rng):
        return headings, np.zeros(len(headings)), np.ones(len(headings), bool)

    ds = generate_dataset(cfg, CTX, labeller=keep)
    np.testing.assert_array_equal(ds.labels, ds.headings)


def test_parquet_rows_have_the_table1_columns_and_metadata(tmp_path):
    cfg = DatasetConfig(n_uavs=2, n_samples=20, seed=1, chunk_size=8, spot_check=0)
    ds = generate_dataset(cfg, CTX)
    path = tmp_path / "d.parquet"
    ds.save(path)
    t = pq.read_table(path)
    for col in ("r", "phi_pi", "phi_2pi", "Phi_pi", "Phi_2pi", "heading_pi", "turn", "uav"):
        assert col in t.column_names
    assert t.num_rows == 40
    r = t["r"].to_numpy().reshape(20, 2)
    np.testing.assert_allclose(r, np.hypot(ds.positions[..., 0], ds.positions[..., 1]))
    phi = t["phi_pi"].to_numpy()
    np.testing.assert_allclose(t["phi_2pi"].to_numpy(), wrap_2pi(phi))
    assert np.all((phi > -np.pi) & (phi <= np.pi))
    np.testing.assert_allclose(t["Phi_pi"].to_numpy().reshape(20, 2), ds.labels)
    meta = json.loads(t.schema.metadata[b"aoaswarm.dataset"])
    assert meta["config"]["seed"] == 1 and meta["config"]["solver"] == "fast"
    assert meta["package_version"] and meta["data_hash"] == ds.data_hash()
    assert meta["context"]["constraints"]["c_low"] == 200.0
    back = HeadingDataset.load(path)
    assert back.data_hash() == ds.data_hash() and back.context() == CTX


def test_foreign_altered_or_corrupt_files_are_value_errors(tmp_path):
    bad = tmp_path / "x.parquet"
    bad.write_bytes(b"not parquet at all")
    with pytest.raises(ValueError, match="cannot read dataset"):
        HeadingDataset.load(bad)
    pq.write_table(pa.table({"a": [1, 2]}), tmp_path / "f.parquet")
    with pytest.raises(ValueError, match="not an aoaswarm dataset"):
        HeadingDataset.load(tmp_path / "f.parquet")
    ds = generate_dataset(DatasetConfig(n_uavs=2, n_samples=4, chunk_size=4, spot_check=0), CTX)
    t = ds.to_table()
    cols = {n: t[n] for n in t.column_names}
    cols["Phi_pi"] = pa.array(t["Phi_pi"].to_numpy() + 0.1)
    pq.write_table(
        pa.table(cols).replace_schema_metadata(t.schema.metadata), tmp_path / "a.parquet"
    )
    with pytest.raises(ValueError, match="hash"):
        HeadingDataset.load(tmp_path / "a.parquet")


def test_paper_style_labels_lift_the_turn_limit():
    cfg = DatasetConfig(n_uavs=2, n_samples=40, seed=2, chunk_size=40, turn_limited=False)
    ds = generate_dataset(cfg, CTX)
    turn = np.abs(wrap_pi(ds.labels - ds.headings))
    assert turn.max() > np.deg2rad(60.0)
    # the label is (up to the 5 deg grid, which turns with the current heading) a function
    # of the geometry only: other current headings give about the same labels
    other = np.random.default_rng(9).uniform(-np.pi, np.pi, ds.headings.shape)
    h2, _, _ = crto_labeller()(ds.positions, other, ds.estimates, cfg.label_context(CTX), None)
    assert np.median(np.abs(wrap_pi(h2 - ds.labels))) <= np.deg2rad(5.0)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"n_uavs": 1}, "n_uavs"),
        ({"n_samples": 0}, "n_samples"),
        ({"seed": -1}, "seed"),
        ({"range_law": "cubic"}, "range_law"),
        ({"cluster_fraction": 1.5}, "cluster_fraction"),
    ],
)
def test_config_validation_names_the_field(kw, match):
    args = {"n_uavs": 2, "n_samples": 10, **kw}
    with pytest.raises(ValueError, match=match):
        DatasetConfig(**args)

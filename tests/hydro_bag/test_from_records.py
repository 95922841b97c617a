"""Simulated records to a bag without ROS, and back with records_from_bag."""

from __future__ import annotations

import numpy as np
import pytest

from hydro_analysis.records import records_from_bag
from hydro_analysis.runconfig import run_config
from hydro_bag import BagError, BagReader, bag_info, write_records_bag
from hydro_experiments.simulate import simulate
from hydro_msgs_py import topics as tp
from hydro_msgs_py.channels import channel_names

RUNS = [("pump", "step"), ("valve", "step"), ("valve", "openloop")]


@pytest.fixture(scope="module", params=RUNS, ids=["-".join(r) for r in RUNS])
def run(request, tmp_path_factory):
    mode, reference = request.param
    records = simulate(run_config(mode=mode, reference=reference, duration=0.3, seed=3),
                       progress=False)
    bag = write_records_bag(records, tmp_path_factory.mktemp("bag") / "bag")
    return mode, records, bag


def test_simulate_fills_every_channel_of_its_drive(run) -> None:
    mode, records, _ = run
    assert set(records) == {"t", "meta", *channel_names(mode)}
    for name in ("x_meas", "p_a_hat", "f_load_hat", "u", "x", "p_b"):
        assert np.all(np.isfinite(records[name])), name
    measured = ("n1_meas", "n2_meas") if mode == "pump" else ("spool_meas",)
    for name in measured:  # the sensor model's readings, as the plant node publishes them
        assert np.all(np.isfinite(records[name])), name


def test_the_bag_read_back_has_the_same_channels_and_values(run) -> None:
    _, records, bag = run
    back = records_from_bag(bag)
    assert set(back) == set(records)
    assert back["meta"]["source"] == "sim"
    for name in records:
        if name != "meta":
            # pressures pass through absolute Pa (+ 101325 Pa): a few ulp of 1e7 Pa
            np.testing.assert_allclose(back[name], records[name], rtol=1e-12, atol=1e-12,
                                       equal_nan=True, err_msg=name)


def test_the_bag_has_the_graph_s_topics_types_and_stamps(run) -> None:
    mode, records, bag = run
    info = {t.name: t for t in bag_info(bag).topics}
    assert set(info) == set(tp.topics_for_mode(mode))
    n = records["t"].size
    for name, topic in info.items():
        assert topic.msgtype == tp.TOPIC_TYPES[name]
        assert topic.message_count == (1 if name == tp.DIAGNOSTICS else n), name
    with BagReader(bag) as reader:
        stamps = [reader.deserialize(m).header.stamp for m in reader.messages(
            topics=[tp.ROD_POSITION])]
    assert [s.sec * 1_000_000_000 + s.nanosec for s in stamps] == \
        [k * tp.SAMPLE_PERIOD_NS for k in range(n)]


def test_the_open_loop_reference_is_a_drive_voltage(run) -> None:
    _, records, bag = run
    open_loop = records["meta"]["reference"] == "openloop"
    assert records_from_bag(bag)["meta"]["open_loop"] == open_loop
    with BagReader(bag) as reader:
        first = reader.deserialize(next(iter(reader.messages(topics=[tp.REFERENCE]))))
    assert list(first.name) == [tp.DRIVE if open_loop else tp.ROD]


def test_a_nan_sample_is_not_written_and_reads_back_as_a_gap(tmp_path) -> None:
    records = simulate(run_config(mode="pump", reference="step", duration=0.1), progress=False)
    records["x_hat"] = records["x_hat"].copy()
    records["v_hat"] = records["v_hat"].copy()
    records["f_load_hat"] = records["f_load_hat"].copy()
    for name in ("x_hat", "v_hat", "f_load_hat"):
        records[name][40:45] = np.nan
    back = records_from_bag(write_records_bag(records, tmp_path / "bag"))
    assert back["meta"]["stamps"][tp.ESTIMATE]["missing"] == 5
    assert np.count_nonzero(np.isnan(back["x_hat"])) == 5


def test_records_without_a_channel_of_their_drive_are_refused(tmp_path) -> None:
    records = simulate(run_config(mode="valve", reference="step", duration=0.05),
                       progress=False)
    del records["spool_meas"]
    with pytest.raises(BagError, match="lack the valve channel.*spool_meas"):
        write_records_bag(records, tmp_path / "bag")


def test_a_rig_s_records_without_truth_give_a_rig_bag(tmp_path) -> None:
    records = simulate(run_config(mode="pump", reference="step", duration=0.05),
                       progress=False)
    rig = {k: v for k, v in records.items() if k not in ("x", "v", "p_a", "p_b", "n1", "n2")}
    back = records_from_bag(write_records_bag(rig, tmp_path / "bag"))
    assert back["meta"]["source"] == "rig"
    assert set(back) == set(rig)


def test_hydro_simulate_bag_holds_the_run_of_its_npz(tmp_path) -> None:
    from hydro_experiments.cli import main
    from hydro_experiments.simulate import load

    code = main(["simulate", "--mode", "valve", "--reference", "step", "--duration", "0.2",
                 "--out", str(tmp_path / "run.npz"), "--bag", str(tmp_path / "bag")])
    assert code == 0
    saved, back = load(tmp_path / "run.npz"), records_from_bag(tmp_path / "bag")
    assert set(saved) == set(back) == {"t", "meta", *channel_names("valve")}
    np.testing.assert_allclose(back["x_meas"], saved["x_meas"], rtol=1e-15, atol=0.0)
    np.testing.assert_allclose(back["p_s_meas"], saved["p_s_meas"], rtol=1e-12, atol=0.0)

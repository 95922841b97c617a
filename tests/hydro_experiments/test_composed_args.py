"""``composed_node``'s command line: which delivery a process of nodes gets (plain rules)."""

from __future__ import annotations

import pytest

from hydro_experiments.composed_node import choose_delivery, parse_delivery, publication_mode

LOOP = ["hydro_plant.node", "hydro_estimator.node", "hydro_controller.node"]
DAQ = ["hydro_daq.node", "hydro_estimator.node", "hydro_controller.node"]


@pytest.mark.parametrize("argv, delivery, rest", [
    (["plant=hydro_plant.node"], None, ["plant=hydro_plant.node"]),
    (["--delivery", "dds", "plant=hydro_plant.node"], "dds", ["plant=hydro_plant.node"]),
    (["--delivery=direct", "p=hydro_plant.node", "--ros-args"], "direct",
     ["p=hydro_plant.node", "--ros-args"]),
])
def test_a_leading_delivery_option_is_taken_off_the_node_arguments(argv, delivery, rest) -> None:
    assert parse_delivery(argv) == (delivery, rest)


@pytest.mark.parametrize("argv", [["--delivery", "shm", "p=hydro_plant.node"],
                                  ["--delivery"], ["--delivery-mode=dds"]])
def test_a_delivery_that_is_not_direct_or_dds_is_refused(argv) -> None:
    with pytest.raises(ValueError, match="--deliver"):
        parse_delivery(argv)


@pytest.mark.parametrize("given, modules, delivery", [
    (None, LOOP, "direct"),  # the plant's loop drives the fast path
    (None, DAQ, "direct"),  # and so does the DAQ bridge's
    (None, ["hydro_estimator.node", "hydro_controller.node"], "dds"),  # no sample source
    ("dds", LOOP, "dds"),
    ("dds", DAQ, "dds"),
    ("direct", ["hydro_estimator.node", "hydro_controller.node"], "direct"),
])
def test_the_fast_path_is_the_default_where_a_sample_source_drives_the_loop(
        given, modules, delivery) -> None:
    assert choose_delivery(given, modules) == delivery


@pytest.mark.parametrize("given", [None, "direct"])
def test_direct_delivery_with_two_sample_sources_is_refused(given) -> None:
    with pytest.raises(ValueError, match="not possible with 2 sample sources"):
        choose_delivery(given, ["hydro_plant.node", *DAQ])


def test_two_sample_sources_are_left_to_dds_when_asked() -> None:
    assert choose_delivery("dds", ["hydro_plant.node", *DAQ]) == "dds"


@pytest.mark.parametrize("delivery, modules, mode", [
    ("direct", LOOP, "ASYNCHRONOUS"),  # every DDS publication is for an observer
    ("direct", [*DAQ, "hydro_controller.reference_node"], "ASYNCHRONOUS"),
    ("direct", ["hydro_plant.node", "hydro_estimator.node"], None),  # the controller's
    ("direct", ["hydro_plant.node"], None),  # samples cross DDS on the critical path
    ("dds", LOOP, None),  # every hop is a DDS write
])
def test_fast_dds_sends_from_its_own_thread_only_where_the_process_holds_the_whole_loop(
        delivery, modules, mode) -> None:
    assert publication_mode(delivery, modules) == mode

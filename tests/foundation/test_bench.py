"""The bench harness: suites by name, numbers out (no speed is asserted anywhere)."""

from __future__ import annotations

import pytest

from microvib import bench, bench_transport


def test_an_unknown_suite_is_refused_by_name(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.command("bench", ["--only", "plant,warp-drive"]) == 2
    assert "warp-drive" in capsys.readouterr().err


@pytest.mark.integration
def test_the_transport_floor_measures_a_real_hop_through_the_lab_router() -> None:
    got = bench_transport.run_bench(quick=True)
    assert got["transport_lost_msgs"] == 0  # every message crossed router, ACL and auth
    per_msg = [got[f"transport_us_per_msg_{side}"] for side in ("pub", "router", "sub")]
    assert all(us > 0 for us in per_msg)
    assert got["transport_floor_us_per_block"] == pytest.approx(
        3 * per_msg[0] + 4 * (per_msg[1] + per_msg[2]))
    # every lever measured in the same run, and every message of each crossed
    for v in bench_transport.VARIANTS:
        assert got[f"transport_lost_msgs{v.suffix}"] == 0, v
        assert got[f"transport_us_per_msg_sub{v.suffix}"] > 0, v
        assert (got[f"transport_us_per_msg_router{v.suffix}"] == 0) == v.peer, v
    assert got["transport_floor_us_per_block_peer"] == pytest.approx(
        got["transport_us_per_msg_pub_peer2"] + 2 * got["transport_us_per_msg_pub_peer"]
        + 4 * got["transport_us_per_msg_sub_peer"])


def test_the_daq_suite_runs_its_service_without_zenoh() -> None:
    # its stand-in link must offer what DaqService.start uses (it lacked watch_presence)
    from microvib.daq import bench as daq_bench

    got = daq_bench.run_bench(quick=True)
    assert got["daq_record_us_per_block_b250"] > 0 and got["daq_blocks_per_s_recording"] > 0

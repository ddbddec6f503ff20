"""A small version of `make soak` (1 M segments there): damaged streams through the Python and
the firmware's framed decoders and the AnySkin reader."""

from __future__ import annotations

import shutil

import pytest

from hardware.soak import main, soak_anyskin, soak_framed


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ is not installed (the firmware decoder)")
def test_framed_soak_loses_no_intact_packet_and_the_firmware_agrees():
    result = soak_framed(4000, seed=7)
    assert result["intact"] > 2000 and result["repeats"] > 200
    assert (result["lost"], result["extra"], result["fresh_wrong"]) == (0, 0, 0)
    assert result["firmware_agrees"] == "True"


@pytest.mark.slow
def test_anyskin_soak_accepts_no_mis_split_frame():
    result = soak_anyskin(4000, seed=7)
    assert result["mis_split_accepted"] == 0
    # the frame after damage that removes a terminator (a cut, garbage) only anchors the next
    assert result["intact_lost"] <= 0.12 * result["intact"]
    # the temporal check refuses flips the value checks pass; what it accepts is smaller
    assert result["rejected_steps"] > 0 and result["flips_accepted"] < result["flips_passing_value_checks"]
    assert result["flips_max_error_accepted_uT"] < result["flips_max_error_passing_value_checks_uT"]


def test_soak_refuses_a_bad_segment_count(capsys):
    assert main(["--segments", "0"]) == 2
    assert "--segments=0" in capsys.readouterr().err

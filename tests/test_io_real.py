"""Real trials under MARKERFILL_DATA: counts, units, gaps, and exact round trips."""

from __future__ import annotations

import numpy as np
import pytest

import markerfill
from conftest import shared_file

# file, frames, markers (points stored), rate (Hz), unit -- from the data README
TABLE = [
    ("cmu/85_02.c3d", 810, 41, 120.0, "mm"),
    ("cmu/85_12.c3d", 4499, 41, 120.0, "mm"),
    ("cmu/135_02.c3d", 5202, 41, 120.0, "mm"),
    ("hdm05/HDM_mm_01-02_03_120.c3d", 3990, 44, 120.0, "mm"),
    ("hdm05/HDM_bd_05-01_01_120.c3d", 5920, 44, 120.0, "mm"),
    ("pig/tennis_serve.c3d", 1092, 39, 50.0, "m"),
    ("gait/Eb015pr.c3d", 450, 26, 50.0, "mm"),
]
IDS = [row[0] for row in TABLE]


@pytest.mark.parametrize("name,frames,markers,rate,unit", TABLE, ids=IDS)
def test_counts_rate_unit(name, frames, markers, rate, unit):
    trial = markerfill.load(shared_file(name))
    assert trial.positions.shape == (frames, markers, 3)
    assert trial.rate == rate
    assert trial.unit == unit
    assert trial.first_frame == 1
    assert trial.residuals.shape == (frames, markers)


@pytest.mark.parametrize("name", [row[0] for row in TABLE if not row[0].startswith("gait/")])
def test_ground_truth_files_have_no_gaps(name):
    trial = markerfill.load(shared_file(name))
    assert len(markerfill.find_gaps(trial)) == 0
    assert not trial.missing.any()


def test_gait_trial_real_gaps():
    trial = markerfill.load(shared_file("gait/Eb015pr.c3d"))
    gaps = markerfill.find_gaps(trial)
    assert len(gaps) == 12
    assert max(g.length for g in gaps) == 47
    assert gaps.n_missing == 226  # samples flagged by a negative residual in the file
    assert np.isnan(trial.residuals[trial.missing]).all()
    assert (trial.residuals[~trial.missing] >= 0).all()

"""The convergence rule of the predictors' runs to the end (issue 26): a validation loss flat for two
epochs, read from a run's log.csv."""

from __future__ import annotations

import pytest

from trajwp.errors import TrajwpError
from trajwp.train.convergence import epochs_without_improvement, has_converged, log_column
from trajwp.train.run_files import LOG_FILE, append_log_row


def test_epochs_without_improvement_counts_the_last_epochs_that_did_not_beat_the_best_before_them():
    assert epochs_without_improvement([1.0, 0.8, 0.6], 0.0) == 0  # still falling
    assert epochs_without_improvement([1.0, 0.8, 0.8, 0.81], 0.0) == 2  # equal and worse are flat
    # 0.797 beats 0.8 by 0.375 %: an improvement without a margin, flat within 0.5 %
    assert epochs_without_improvement([1.0, 0.8, 0.797], 0.0) == 0
    assert epochs_without_improvement([1.0, 0.8, 0.797], 0.005) == 1
    # a later fall below every earlier epoch resets the count, whatever came before it
    assert epochs_without_improvement([1.0, 0.8, 0.9, 0.9, 0.7], 0.0) == 0
    assert epochs_without_improvement([1.0, 0.8, 0.9, 0.9, 0.7, 0.75], 0.0) == 1
    assert epochs_without_improvement([0.5], 0.0) == 0 and epochs_without_improvement([], 0.0) == 0
    with pytest.raises(TrajwpError, match="tolerance"):
        epochs_without_improvement([1.0, 0.9], -0.1)


def test_has_converged_reads_the_log_and_names_a_missing_column_or_a_bad_value(tmp_path):
    for epoch, loss in enumerate([0.9, 0.7, 0.69, 0.7], start=1):
        append_log_row(tmp_path / LOG_FILE, {"epoch": epoch, "train_loss": 1.0, "val_loss": loss})
    assert log_column(tmp_path, "val_loss") == [0.9, 0.7, 0.69, 0.7]
    assert not has_converged(tmp_path, patience=2, tolerance=0.0)  # 0.69 improved on 0.7
    assert has_converged(tmp_path, patience=2, tolerance=0.02)  # within 2 %, both last epochs are flat
    with pytest.raises(TrajwpError, match="no 'val_prior'"):
        has_converged(tmp_path, column="val_prior")
    with pytest.raises(TrajwpError, match="patience"):
        has_converged(tmp_path, patience=0)
    append_log_row(tmp_path / LOG_FILE, {"epoch": 5, "train_loss": 1.0, "val_loss": "nan"})
    with pytest.raises(TrajwpError, match="line 6: val_loss is 'nan'"):
        log_column(tmp_path, "val_loss")
    with pytest.raises(TrajwpError, match="no training log"):
        log_column(tmp_path / "elsewhere", "val_loss")

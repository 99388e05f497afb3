"""`localization_sweep`: one world, one map error, one seed (the full sweep is a benchmark)."""
from __future__ import annotations

import json

import pytest

from rover_sim.studies.localization_sweep import main


def test_a_one_seed_sweep_writes_every_condition(tmp_path, capsys):
    assert main(["--worlds", "patches_flat", "--map-errors", "0,0.3", "--seeds", "1", "--workers", "1", "--out", str(tmp_path)]) == 0
    sweep = json.loads((tmp_path / "sweep.json").read_text())
    rows = sweep["worlds"]["patches_flat"]
    assert set(rows) == {"none", "0", "0.3"} and sweep["seeds"] == [1000]
    assert (sweep["soil_error"], sweep["soil_tolerance"]) == (0.1, 0.1)
    assert rows["0"]["misclassified_fraction_mean"] == 0.0 and rows["0.3"]["misclassified_fraction_mean"] == pytest.approx(0.3, abs=0.011)
    assert rows["none"]["misclassified_fraction_mean"] is None
    # The single-soil estimator does not read the map: the same in every condition.
    singles = {label: row["slip_corrected"]["final_error_pct_of_distance"]["median"] for label, row in rows.items()}
    assert len(set(singles.values())) == 1
    assert (tmp_path / "fig_sweep.png").stat().st_size > 10_000
    assert "patches_flat   map 0.3" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["--map-errors", "0.95"], ["--worlds", "moon"], ["--map-errors", "x"], ["--soil-tolerance", "0"]])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and capsys.readouterr().err.count("\n") == 1

"""scripts/results_tables.py: the pages' tables are the results files' (make docs runs --check)."""

from __future__ import annotations

import importlib.util

import pytest

from tests.conftest import ROOT

spec = importlib.util.spec_from_file_location("results_tables", ROOT / "scripts" / "results_tables.py")
results_tables = importlib.util.module_from_spec(spec)
spec.loader.exec_module(results_tables)


def test_every_page_holds_the_tables_its_results_files_give():
    assert results_tables.main(["--check"]) == 0


@pytest.mark.parametrize(
    ("page", "words"),
    [
        ("<!-- results:baselines -->\nold\n", "has no <!-- /results:baselines --> after it"),
        ("<!-- results:nope -->\n<!-- /results:nope -->\n", "nope/results.csv"),
    ],
)
def test_a_missing_marker_or_results_file_is_named(page, words):
    with pytest.raises((ValueError, OSError)) as err:
        results_tables.refresh(page)
    assert words in str(err.value)

"""ni_mav.campaign.executor: what is left to fly, resuming, and refusing another campaign's
results (Dask itself is exercised in tests/integration/test_campaign.py)."""

from __future__ import annotations

import pytest

from ni_mav.campaign.distribution import load_campaign
from ni_mav.campaign.executor import Batch, CampaignError, plan, prepare_output

pa = pytest.importorskip("pyarrow")


def test_a_fresh_campaign_plans_every_batch_of_every_controller():
    todo = plan(("ni", "px4"), 620, 250, [])
    assert todo == [Batch("ni", 0, 250), Batch("ni", 250, 500), Batch("ni", 500, 620),
                    Batch("px4", 0, 250), Batch("px4", 250, 500), Batch("px4", 500, 620)]


def test_parts_already_written_are_skipped_and_a_larger_campaign_extends_them():
    done = [Batch("ni", 0, 250), Batch("ni", 250, 500), Batch("ni", 500, 620), Batch("px4", 0, 250)]
    assert plan(("ni", "px4"), 620, 250, done) == [Batch("px4", 250, 500), Batch("px4", 500, 620)]
    assert plan(("ni",), 1000, 250, done) == [Batch("ni", 620, 750), Batch("ni", 750, 1000)]
    assert plan(("ni",), 620, 250, done) == []


def test_an_output_directory_of_another_campaign_is_refused(tmp_path, repo_root):
    spec = load_campaign(repo_root / "configs" / "campaign-f450.toml")
    prepare_output(tmp_path, spec, 100, 50)
    prepare_output(tmp_path, spec, 200, 50)                   # the same campaign: fine
    other = tmp_path / "other.toml"
    other.write_text(spec.text.replace("seed = 1 ", "seed = 2 "))
    with pytest.raises(CampaignError, match="another campaign"):
        prepare_output(tmp_path, load_campaign(other), 100, 50)


def test_without_the_cluster_extra_the_command_says_how_to_get_it(monkeypatch, capsys):
    import sys

    from ni_mav.cli import main

    monkeypatch.setitem(sys.modules, "dask.distributed", None)       # import fails
    assert main(["campaign", "--runs", "10", "--out", "nowhere"]) == 3
    assert "pip install 'ni-mav[cluster]'" in capsys.readouterr().err

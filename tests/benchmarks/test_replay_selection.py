"""benchmarks/replay_selection.py: the replayed choice follows the evaluation's re-selection rule."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import pytest

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "replay_selection.py"


@pytest.fixture()
def replay_mod(monkeypatch):
    spec = importlib.util.spec_from_file_location("replay_selection", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)

    def fake_select(trial, keep, holds):
        """The selector stand-in: the kept candidate with the highest hold estimate; its part as recorded."""
        keep = list(keep)
        j = max(range(len(keep)), key=lambda k: holds[keep[k]])
        return SimpleNamespace(index=j, part=trial["parts"][keep[j]])

    monkeypatch.setattr(mod, "_select", fake_select)
    return mod


def _trial(outcomes, parts, holds):
    return {"candidates": [object()] * len(outcomes), "outcomes": outcomes, "parts": parts, "holds": holds,
            "human_part": "handle", "recorded": {"success": False}, "scene_id": "s", "task": "t"}


def _o(success=False, reselect=None):
    return {"success": success, "reselect": reselect}


def test_a_motion_failure_hands_over_to_the_next_choice(replay_mod):
    t = _trial([_o(reselect="IK"), _o(success=True), _o()], ["head", "head", "head"], [0.9, 0.8, 0.1])
    assert replay_mod.replay_case(t, t["holds"]) == (True, 1)
    # with other hold estimates the first choice is the failing third candidate: no re-selection
    assert replay_mod.replay_case(t, [0.1, 0.2, 0.9]) == (False, 2)


def test_reselection_stops_when_only_the_human_part_is_left(replay_mod):
    t = _trial([_o(reselect="collides"), _o(success=True)], ["head", "handle"], [0.9, 0.8])
    assert replay_mod.replay_case(t, t["holds"]) == (False, 0)


def test_replay_counts_upstream_cases_as_recorded_and_parses_weights(replay_mod):
    t = _trial([_o(success=True)], ["head"], [0.5])
    up = {"upstream": True, "recorded": {"success": True}, "scene_id": "u", "task": "t"}
    total, rows = replay_mod.replay([t, up])
    assert total == 2 and rows[0][3] is True and rows[1][3] is True
    assert replay_mod._parse_weights(["hold=2,3", "centre=0.9"]) == [{"hold": 2.0}, {"hold": 3.0}, {"centre": 0.9}]
    with pytest.raises(SystemExit):
        replay_mod._parse_weights(["hold"])

"""The referring phrase of a request: which of several objects of the named class it means."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.referring import COLOUR_PROTOTYPES, ReferringPhrase, colour_name, colour_share
from llm_handover.errors import InputError
from llm_handover.reasoning import object_from_task, referring_from_task, task_from_utterance


@pytest.mark.parametrize("task, obj, kind, value", [
    ("hand me the mug on the left, I want to drink", "mug", "side", "left"),
    ("Hand me the mug to your right, I need to pour tea", "mug", "side", "right"),
    ("pass me the leftmost knife", "knife", "side", "left"),
    ("Hand me the bigger mug, I need to drink", "mug", "size", "bigger"),
    ("give me the small spoon", "spoon", "size", "smaller"),
    ("hand me the mug nearest to you", "mug", "distance", "nearer"),
    ("hand me the farther bottle, I need to pour water", "bottle", "distance", "farther"),
    ("hand me the hammer at the back", "hammer", "distance", "farther"),
    ("Hand me the red mug, I need to drink", "mug", "colour", "red"),
    ("hand me the gray spraying bottle on the right", "spraying bottle", "colour", "grey"),
    ("hand me the spraying bottle on the right", "spraying bottle", "side", "right"),
])
def test_qualifiers_are_read_and_the_noun_stays_clean(task, obj, kind, value):
    r = referring_from_task(task, obj)
    assert (r.kind, r.value) == (kind, value) and obj in r.text
    assert object_from_task(task) == obj  # the object noun is the class, without the qualifier


@pytest.mark.parametrize("task", ["hand me the mug, I need to drink", "Hand me the mug, I need to pour it to the left",
                                  "hand me the screwdriver", "a mug"])
def test_no_qualifier_is_none(task):
    assert referring_from_task(task, "mug") is None


def test_the_post_handover_task_drops_the_qualifier():
    assert task_from_utterance("hand me the mug on the left, I want to drink tea") == "drink tea"


def test_bad_phrases_and_colour_names():
    with pytest.raises(InputError, match="kind 'colourful' is unknown"):
        ReferringPhrase("colourful", "red")
    with pytest.raises(InputError, match="is not one of"):
        ReferringPhrase("side", "up")
    for name, rgb in COLOUR_PROTOTYPES.items():
        assert colour_name(np.array(rgb)) == name
    assert colour_name(np.array([0.7, 0.1, 0.1])) == "red" and colour_name(np.array([0.1, 0.1, 0.1])) == "black"
    assert ReferringPhrase("side", "left").noun_phrase("mug") == "mug on the left"
    assert ReferringPhrase("size", "bigger").noun_phrase("mug") == "bigger mug"


def test_a_two_coloured_object_is_named_by_its_larger_piece():
    """60 % red pixels and 40 % blue: the mean colour is neither, the share says red."""
    rng = np.random.default_rng(0)
    red, blue = np.array(COLOUR_PROTOTYPES["red"]), np.array(COLOUR_PROTOTYPES["blue"])
    rgb = np.vstack([red + rng.normal(0, 0.03, (60, 3)), blue + rng.normal(0, 0.03, (40, 3))]).clip(0, 1)
    assert colour_name(rgb.mean(axis=0)) not in ("red", "blue")
    assert colour_share(rgb, "red") == pytest.approx(0.6) and colour_share(rgb, "blue") == pytest.approx(0.4)
    assert colour_share(rgb[:0], "red") == 0.0

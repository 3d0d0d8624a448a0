"""The referring phrase of a request: which of several objects of the named class it means."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.referring import COLOUR_PROTOTYPES, ReferringPhrase, colour_name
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

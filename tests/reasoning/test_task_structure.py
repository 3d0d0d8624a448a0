"""The offline reasoner reads the task's structure (issue #23): the instrument part, the object as the
target, part conditions, nouns vs verbs, other languages, the `understood` flag, order-free answers and
explanations built from the decisions. Phrasings here are written for the tests; the evaluation pairs
live in ``reasoning_pairs_task.json``."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from llm_handover.llm.offline.affordance import match_actions, reason
from llm_handover.llm.offline.task_structure import detect_language, read_task
from llm_handover.reasoning.task import reason_about_task, task_from_utterance


def _hr(obj, task, parts=None):
    tr = reason_about_task(obj, task, parts)
    return tr.human_grasp_part, tr.robot_grasp_part, tr


# ---- instrument part ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "obj,task,parts,human,functional",
    [
        ("screwdriver", "knock the peg in with the handle", None, "shaft", "handle"),
        ("hammer", "use the handle to prod the clay", None, "head", "handle"),
        ("ladle", "reach the jar with the handle end", ["handle", "bowl"], "bowl", "handle"),
        ("knife", "squash the clove with the flat of the blade", None, "handle", "blade"),  # the usual end: unchanged
    ],
)
def test_a_part_named_as_the_instrument_is_the_functional_part(obj, task, parts, human, functional):
    h, r, tr = _hr(obj, task, parts)
    assert tr.object_parts[0] == functional and h == human and r != h
    assert tr.understood


def test_the_back_of_the_object_means_its_main_part():
    tr = reason_about_task("pan", "flatten the cutlet with the back of the pan")
    assert tr.object_parts[0] == "body" and tr.human_grasp_part == "handle"


# ---- object as target -------------------------------------------------------------------------------------
def test_the_object_as_the_target_leaves_the_work_site_free():
    h, r, tr = _hr("hammer", "varnish the hammer's handle")
    assert (h, r) == ("head", "handle") and tr.object_parts[0] == "handle"
    h, r, tr = _hr("mug", "the handle fell off, I want to glue it back")
    assert h == "body" and r == "rim" and tr.object_parts[0] == "handle"  # a detached part is no robot grasp
    h, r, _ = _hr("plier", "oil the pivot")
    assert (h, r) == ("handles", "jaws")


def test_a_sharp_part_stays_out_of_the_hand_even_when_the_handle_is_worked_on():
    h, r, _ = _hr("knife", "the knife's handle rivet needs tightening")
    assert (h, r) == ("handle", "blade")


# ---- part condition -----------------------------------------------------------------------------------------
def test_a_part_said_to_be_hot_damaged_or_dirty_is_not_given_to_the_hand():
    assert _hr("mug", "careful, the handle is chipped; I want a drink")[0] == "body"
    assert _hr("screwdriver", "the handle is oily, loosen the screw")[0] == "shaft"
    assert _hr("pan", "the handle is scalding, carry the pan over", ["handle", "side handle", "body"])[0] == "side handle"
    # a condition on a part the hand does not take changes nothing
    assert _hr("spoon", "the bowl is hot, stir the sauce")[:2] == ("handle", "bowl")
    # a condition stated before "I need to" survives the utterance parser
    assert task_from_utterance("the handle is greasy, but I need to tighten a screw").startswith("the handle")


# ---- nouns vs verbs, unknown verbs, no use ----------------------------------------------------------------------
def test_nouns_built_on_verbs_do_not_fire_the_verb():
    assert match_actions("put the sprayer in the drawer") == []
    assert [a.name for a, _ in match_actions("spray the roses")] == ["spray"]
    assert match_actions("put the hammer away", ["hammer"]) == []
    assert [a.name for a, _ in match_actions("hammer the peg", ["hammer"])] == ["strike"]


def test_not_understood_is_flagged_with_the_reason_and_gives_the_default():
    default = _hr("hammer", "ok")
    assert not default[2].understood and "no action" in default[2].understanding
    for task in ("frobnicate the flange", "stow the hammer in the cupboard", "Muszę wbić gwóźdź"):
        h, r, tr = _hr("hammer", task)
        assert (h, r) == default[:2] and not tr.understood and tr.understanding
    assert "moves or stores" in _hr("hammer", "stow the hammer in the cupboard")[2].understanding
    assert "language" in _hr("hammer", "Muszę wbić gwóźdź")[2].understanding
    assert _hr("knife", "slice the ham")[2].understood


# ---- other languages ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "obj,task,lang,human,robot",
    [
        ("knife", "Je veux trancher le fromage", "fr", "handle", "blade"),
        ("spoon", "Ich muss den Deckel mit dem Griff aufhebeln", "de", "bowl", "handle"),
        ("mug", "Quiero beber agua", "es", "handle", "body"),
        ("hammer", "Le manche est fêlé, je veux le réparer", "fr", "head", "handle"),
    ],
)
def test_french_german_spanish_tasks_are_read(obj, task, lang, human, robot):
    pytest.importorskip("simplemma")  # the nlp extra (installed by scripts/bootstrap.sh)
    assert detect_language(task)[0] == lang
    h, r, tr = _hr(obj, task)
    assert (h, r) == (human, robot) and tr.understood
    assert tr.post_handover_task.startswith("Read from")


def test_a_shared_word_does_not_make_english_foreign():
    assert detect_language("pour")[0] == "en" and detect_language("stir the soup in the pot")[0] == "en"


# ---- unknown part names -----------------------------------------------------------------------------------------
def test_an_unknown_part_name_is_not_given_to_the_hand_over_a_known_one():
    assert _hr("sickle", "reap the oats", ["crescent", "grip"])[0] == "grip"
    assert _hr("spokeshave", "smooth the chair leg", ["body", "iron"])[0] == "body"
    tr = reason_about_task("gadget", "cut the twine", ["alpha", "beta"])  # nothing tells them apart: say so
    assert not tr.understood and "tell nothing" in tr.understanding


_OBJECTS = [
    ("screwdriver", None), ("mug", None), ("spraying bottle", None), ("scissor", None), ("stapler", None),
    ("kettle", ["handle", "body", "spout", "lid"]), ("umbrella", ["handle", "shaft", "canopy"]),
    ("plane", ["tote", "iron", "sole"]), ("gizmo", ["alpha", "beta", "gamma"]), ("sickle", ["crescent", "grip"]),
    ("wine glass", ["bowl", "stem", "base"]), ("paint roller", ["handle", "frame", "roller"]),
]
_TASKS = [
    "ok", "cut the rope", "hammer a nail", "use the handle to push the button", "the handle is hot, pour the tea",
    "glue the handle back on", "drink", "spray the plants", "frobnicate", "Je dois couper le pain",
    "put it in the drawer", "stir the paint with the handle end", "the body is cracked, hold my pens",
]


@settings(max_examples=120, deadline=None)
@given(obj=st.sampled_from(_OBJECTS), task=st.sampled_from(_TASKS), data=st.data())
def test_the_answer_does_not_depend_on_the_order_of_the_part_list(obj, task, data):
    name, parts = obj
    from llm_handover.core.catalog import CLASS_PARTS

    parts = list(parts or CLASS_PARTS[name])
    perm = data.draw(st.permutations(parts))
    a = reason(name, task, parts)
    b = reason(name, task, list(perm))
    assert (a.human, a.robot, a.functional, a.understood, a.description) == (b.human, b.robot, b.functional, b.understood,
                                                                          b.description)


def test_every_order_of_a_three_part_list_gives_one_answer():
    answers = {(r.human, r.robot, tuple(r.functional)) for p in itertools.permutations(["tote", "iron", "sole"])
               for r in [reason("hand plane", "plane the board", list(p))]}
    assert len(answers) == 1


# ---- explanations ---------------------------------------------------------------------------------------------------
def test_explanations_are_about_the_task_not_the_pasted_input():
    task = "Did you hear the news? Anyway, I need to slice the bread"
    tr = reason_about_task("knife", task)
    d = tr.post_handover_task
    assert task not in d and "Did you hear" not in d and "news" not in d
    assert "slice the bread" in d and "blade" in d and "handle" in d
    tr = reason_about_task("screwdriver", "use the handle to knock the wedge loose")
    assert "names the handle" in tr.post_handover_task and "holds the shaft" in tr.post_handover_task


def test_read_task_reports_the_structure():
    ts = read_task("mug", "the handle is cracked, so I'd like to glue it", ["body", "handle", "rim"],
                   {"body": "body", "handle": "handle", "rim": "rim"})
    assert ts.conditions == {"handle": "damaged"} and ts.target == "handle" and ts.instrument is None


def test_the_part_the_object_is_held_by_goes_to_the_hand():
    h, r, tr = _hr("mug", "carry it over by the body")
    assert h == "body" and r != "body" and tr.understood
    # "by" after a verb that does not hold the object names the instrument
    assert _hr("ladle", "hang the ladle up by its handle", ["handle", "bowl"])[:2] == ("bowl", "handle")


def test_the_run_summary_says_when_the_task_was_not_understood():
    from types import SimpleNamespace

    import numpy as np

    from llm_handover.pipeline import summary_lines

    def result(tr):
        return SimpleNamespace(
            object_name="hammer", task=tr.task, reasoning=tr, parts=[], hidden_part=None, completion=None, grounding=None,
            selection=SimpleNamespace(part="handle", index=0), candidates=[],
            n_generated=0, grasp=SimpleNamespace(width=0.04, center=np.zeros(3)), handover=None, simulation=None,
            timings_ms={}, llm_calls=0, artifacts={},
        )

    lines = summary_lines(result(reason_about_task("hammer", "frobnicate the flange")))
    assert any(line.startswith("task not understood: no known task verb") for line in lines)
    assert not any("not understood" in line for line in summary_lines(result(reason_about_task("hammer", "drive a nail"))))


def test_without_the_nlp_extra_english_is_read_and_other_languages_are_flagged():
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    code = textwrap.dedent("""
        import sys
        class Hide:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] == "simplemma":
                    raise ImportError("blocked")
                return None
        sys.meta_path.insert(0, Hide())
        from llm_handover.reasoning.task import reason_about_task
        en = reason_about_task("screwdriver", "knock the peg in with the handle")
        fr = reason_about_task("knife", "Je dois couper le pain")
        print(en.human_grasp_part, en.understood, fr.understood, "nlp" in fr.understanding)
    """)
    src = Path(__file__).resolve().parents[2] / "src"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["shaft", "True", "False", "True"]

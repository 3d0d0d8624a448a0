"""General affordance knowledge for offline task reasoning.

Three tables, all stated in general terms — part nouns, task verbs, object categories — never keyed to
an object-task pair:

* :data:`PART_KINDS` — what each kind of part is: how much it is made for a hand (``hand``), physical
  properties (sharp, blunt, rigid, soft, thin, pointed, concave, opening, mouth contact, removable,
  actuator, ...), where it sits along the object (``pos``: 0 = the end a hand holds, 1 = the working
  end) and how well a parallel-jaw gripper can hold it (``size``).
* :data:`ACTIONS` — what a task verb needs from the part that touches the environment: properties
  with weights (``needs``/``avoid``), the parts *made* for that action (``designed``), the parts the hand
  operates while doing it (``actuators``) and how to say it (``contact``).
* :data:`CATEGORIES` — object categories by head noun (hammer, mallet, axe → handle + head; kettle,
  teapot, jug → handle + body + spout + lid; ...) to infer a part list for an unknown object, plus a few
  category-level shape facts (a screwdriver's handle is thick, a spoon's is thin and flat).

:func:`reason` combines them: score every part for the task's contact role, pick the human grasp part
(made for the hand, not the contact part, away from it, or the part the hand operates) and the robot
grasp part (a different, graspable part, away from the human's, not touching mouths, not removable,
not soft). Each step is explained in the returned :class:`Reasoning`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field

# ------------------------------------------------------------------------------------------------
# parts


@dataclass(frozen=True)
class PartKind:
    name: str
    aliases: tuple[str, ...] = ()
    hand: float = 0.3  # 1: made to be held by a hand (handle) ... 0: never held (blade)
    props: dict[str, float] = field(default_factory=dict)
    pos: float = 0.5  # 0: the held end, 0.5: middle, 1: the working end
    size: float = 0.5  # how well a parallel-jaw gripper can hold it (0 tiny/fragile .. 1 large, rigid)
    what: str = ""  # one-line description, used in explanations


def _pk(name, aliases=(), hand=0.3, pos=0.5, size=0.5, what="", **props) -> PartKind:
    return PartKind(name, tuple(aliases), hand, dict(props), pos, size, what)


#: Kinds of parts. Plural forms and multi-word names are matched by :func:`part_kind`.
PART_KINDS: tuple[PartKind, ...] = (
    _pk("handle", ("grip", "haft", "hilt", "helve", "handgrip", "knob handle", "crook"), hand=1.0, pos=0.0, size=0.8,
        what="the part made for the hand", rigid=1.0, elongated=1.0, blunt=0.8, end=1.0, thin=0.5, bulky=0.4, flat=0.3),
    _pk("handles", ("grips", "handle grips", "finger loops", "loops", "bows"), hand=1.0, pos=0.0, size=0.7,
        what="the pair of handles the hand squeezes", rigid=1.0, elongated=1.0, end=1.0, actuator=0.8, thin=0.4),
    _pk("arms", ("arm", "legs", "levers"), hand=0.8, pos=0.2, size=0.6,
        what="the pair of arms the hand squeezes", rigid=0.8, elongated=1.0, thin=0.6, actuator=0.8),
    _pk("stem", ("stalk",), hand=0.7, pos=0.5, size=0.5,
        what="the thin stem the fingers hold", rigid=0.8, elongated=1.0, thin=1.0, middle=1.0),
    _pk("shaft", ("rod", "shank", "stick", "pole", "spindle"), hand=0.45, pos=0.6, size=0.6,
        what="the long thin middle section", rigid=1.0, elongated=1.0, thin=1.0, middle=1.0),
    _pk("tip", ("point", "nib", "bit", "prong tip", "tips", "point end"), hand=0.05, pos=1.0, size=0.15,
        what="the small end that engages the target", pointed=1.0, thin=1.0, end=1.0, small=1.0, rigid=0.8, flat=0.3),
    _pk("blade", ("cutting edge", "edge", "knife edge", "cutter"), hand=0.0, pos=1.0, size=0.7,
        what="the thin sharp edge", sharp=1.0, edge=1.0, thin=1.0, flat=0.8, rigid=0.8, end=1.0, elongated=0.5),
    _pk("blades", (), hand=0.0, pos=1.0, size=0.6,
        what="the pair of sharp edges", sharp=1.0, edge=1.0, thin=1.0, flat=0.7, rigid=0.8, end=1.0, elongated=0.5),
    _pk("head", ("hammer head", "mallet head", "striking face", "face", "striker"), hand=0.1, pos=1.0, size=0.7,
        what="the heavy end", heavy=1.0, blunt=1.0, rigid=1.0, bulky=1.0, broad=0.6, end=1.0),
    _pk("brush head", ("brush", "head of the brush"), hand=0.15, pos=1.0, size=0.5,
        what="the head carrying the bristles", bristles=1.0, soft=0.8, end=1.0, mouth=0.6),
    _pk("bristles", ("hairs", "fibres", "fibers", "tuft"), hand=0.0, pos=1.0, size=0.25,
        what="the soft bristles", bristles=1.0, soft=1.0, end=1.0),
    _pk("bowl", ("scoop", "cup", "ladle bowl", "spoon bowl"), hand=0.2, pos=1.0, size=0.6,
        what="the shallow concave end", concave=1.0, container=0.8, broad=0.6, rigid=0.8, end=1.0, mouth=0.5, blunt=0.6),
    _pk("body", ("main body", "container", "reservoir", "vessel", "tank", "housing", "casing", "pot", "can"),
        hand=0.6, pos=0.4, size=1.0,
        what="the main body", bulky=1.0, container=0.8, broad=0.8, rigid=0.8, heavy=0.6, blunt=0.8, middle=0.6),
    _pk("cooking surface", ("surface", "pan body", "plate", "pan"), hand=0.1, pos=1.0, size=0.9,
        what="the flat heated surface", broad=1.0, flat=1.0, container=0.5, hot=1.0, rigid=1.0, end=1.0, blunt=0.8),
    _pk("rim", ("lip", "brim", "mouth", "edge of the cup"), hand=0.1, pos=1.0, size=0.3,
        what="the upper edge the lips touch", mouth=1.0, opening=1.0, end=1.0, thin=0.5),
    _pk("neck", ("throat",), hand=0.45, pos=0.8, size=0.5,
        what="the narrow passage to the opening", elongated=0.6, opening=0.7, thin=0.5, middle=0.5),
    _pk("cap", ("stopper", "cork", "top", "screw cap", "closure"), hand=0.2, pos=1.0, size=0.35,
        what="the removable closure", removable=1.0, cover=1.0, end=1.0, small=0.6),
    _pk("lid", ("cover",), hand=0.2, pos=1.0, size=0.5,
        what="the removable lid", removable=1.0, cover=1.0, end=1.0, broad=0.5),
    _pk("spout", ("pouring spout", "beak", "rose"), hand=0.0, pos=1.0, size=0.2,
        what="the spout the liquid leaves by", opening=1.0, emitter=1.0, thin=0.6, small=0.6, end=0.8),
    _pk("nozzle", ("sprayer", "spray head", "jet"), hand=0.05, pos=1.0, size=0.15,
        what="the nozzle the spray leaves by", emitter=1.0, opening=1.0, small=1.0, end=1.0),
    _pk("trigger", ("lever trigger", "pump", "plunger"), hand=0.7, pos=0.8, size=0.3,
        what="the trigger a finger pulls", actuator=1.0, small=0.4),
    _pk("pivot", ("hinge", "joint", "pivot screw", "rivet", "fulcrum"), hand=0.1, pos=0.5, size=0.2,
        what="the joint", hinge=1.0, small=1.0, middle=1.0),
    _pk("jaws", ("jaw", "pincers", "gripping jaws", "nose"), hand=0.0, pos=1.0, size=0.5,
        what="the gripping jaws", gripping=1.0, rigid=1.0, end=1.0, heavy=0.7, pointed=0.3),
    _pk("base", ("stand", "foot", "bottom", "anvil"), hand=0.3, pos=0.2, size=0.8,
        what="the flat base", broad=1.0, flat=1.0, rigid=1.0, heavy=0.6, bottom=1.0),
    _pk("upper arm", ("top arm", "lever arm", "press arm"), hand=0.5, pos=0.8, size=0.7,
        what="the upper arm pressed down", actuator=1.0, elongated=0.8, rigid=1.0),
    _pk("tines", ("prongs", "teeth of the fork", "spikes"), hand=0.0, pos=1.0, size=0.4,
        what="the pointed tines", pointed=1.0, mouth=0.8, end=1.0, thin=0.6),
    _pk("wires", ("whisk head", "balloon", "loops of wire", "wire loops", "whisk wires"), hand=0.0, pos=1.0, size=0.45,
        what="the wire loops", wire=1.0, soft=0.4, end=1.0),
    _pk("ferrule", ("collar", "sleeve"), hand=0.3, pos=0.7, size=0.45,
        what="the metal sleeve holding the bristles", rigid=1.0, middle=1.0, small=0.3),
    _pk("canopy", ("cover fabric", "fabric", "shade"), hand=0.0, pos=1.0, size=0.5,
        what="the fabric canopy", soft=1.0, broad=1.0, cover=1.0, end=1.0),
    _pk("barrel", ("roller", "cylinder", "drum"), hand=0.5, pos=0.5, size=0.9,
        what="the cylindrical barrel", bulky=1.0, elongated=1.0, rigid=1.0, middle=1.0, broad=0.6),
    _pk("teeth", ("tooth", "serration"), hand=0.0, pos=1.0, size=0.5,
        what="the row of teeth", pointed=0.6, edge=0.7, thin=1.0, end=1.0, sharp=0.4),
    _pk("worm", ("spiral", "screw", "helix", "corkscrew spiral"), hand=0.0, pos=1.0, size=0.2,
        what="the spiral worm", pointed=1.0, thin=1.0, end=1.0),
    _pk("switch", ("button", "key"), hand=0.3, pos=0.5, size=0.15,
        what="the switch a finger presses", actuator=1.0, small=1.0),
    _pk("working end", ("working part", "end", "business end"), hand=0.05, pos=1.0, size=0.5,
        what="the working end", end=1.0, rigid=0.6),
)

_NEUTRAL = PartKind("?", (), 0.3, {}, 0.5, 0.5, "a part")

_PART_INDEX: dict[str, PartKind] = {}
for _k in PART_KINDS:
    for _n in (_k.name, *_k.aliases):
        _PART_INDEX.setdefault(_n, _k)


def _singular(word: str) -> str:
    if word.endswith("ies") and len(word) > 4:
        return word[:-3] + "y"
    if word.endswith(("ches", "shes", "sses", "xes")):
        return word[:-2]
    if word.endswith("s") and not word.endswith("ss") and len(word) > 3:
        return word[:-1]
    return word


def _norm(text: str) -> str:
    return " ".join(re.sub(r"[^a-z0-9+ ]", " ", text.lower().replace("_", " ").replace("-", " ")).split())


def part_kind(name: str) -> PartKind:
    """The kind of a part name: exact, then singular/plural, then its head noun, then any word."""
    n = _norm(name)
    if n in _PART_INDEX:
        return _PART_INDEX[n]
    words = n.split()
    for cand in (" ".join(_singular(w) for w in words), n + "s"):
        if cand in _PART_INDEX:
            kind = _PART_INDEX[cand]
            return kind
    for w in reversed(words):  # head noun first ("cooking surface" -> surface, "upper arm" -> arm)
        for cand in (w, _singular(w)):
            if cand in _PART_INDEX:
                return _PART_INDEX[cand]
    head = _singular(words[-1]) if words else ""
    if len(head) > 4 and head.endswith(("er", "or")):  # an agent noun (cutter, scraper, striker): a working part
        return PartKind(name, (), 0.05, {"end": 1.0, "unknown": 1.0, "maybe_sharp": 1.0}, 1.0, 0.5, "a working part")
    # an unfamiliar name: nothing known, and it may be sharp (a sickle's crescent, a plane's iron)
    return PartKind(name, (), _NEUTRAL.hand, {"unknown": 1.0, "maybe_sharp": 1.0}, _NEUTRAL.pos, _NEUTRAL.size, "a part")


# ------------------------------------------------------------------------------------------------
# actions


@dataclass(frozen=True)
class Action:
    name: str
    pattern: str  # regex on the normalised task text
    needs: dict[str, float]
    avoid: dict[str, float] = field(default_factory=dict)
    designed: tuple[str, ...] = ()  # part kinds made for this action
    actuators: tuple[str, ...] = ()  # part kinds the hand operates while doing it
    contact: str = "touches"  # "the <part> <contact> <target>"
    gerund: str = ""


def _act(name, pattern, needs, avoid=None, designed=(), actuators=(), contact="touches", gerund=""):
    return Action(name, pattern, dict(needs), dict(avoid or {}), tuple(designed), tuple(actuators), contact, gerund or name)


_SOFT = {"soft": 2.0}
#: Task verbs. Order matters only for ties; every matching action contributes.
ACTIONS: tuple[Action, ...] = (
    _act("strike", r"\b(hammer\w*|hit(s|ting)?|pound\w*|knock\w*|bang\w*|tap(s|ped|ping)?|strik\w*|smash\w*|whack\w*|bash\w*|"
         r"crack\w* (a |the |some )?(nut|walnut|shell|ice)\w*|drum\w*|beat\w* (a |the )?drum\w*|xylophone|gong|bell|"
         r"nail\w*|drive (in )?(a |the )?(nail|peg|stake|tack)\w*|tenderi[sz]\w*|flatten\w* (the )?meat)\b",
         needs={"blunt": 1.0, "heavy": 1.0, "bulky": 0.8, "rigid": 1.0, "end": 0.6, "broad": 0.3},
         avoid={"sharp": 1.5, "pointed": 1.0, "soft": 2.0, "removable": 1.0, "hinge": 1.0},
         designed=("head",), contact="strikes", gerund="striking"),
    _act("cut", r"\b(cut\w*|slic\w*|chop\w*|carv\w*|dic(e|ing)\b|minc\w*|trim\w*|snip\w*|sever\w*|saw(ing)?\b|fillet\w*|"
         r"shear\w*|whittl\w*|peel\w*|prun\w*|open (a |the )?(package|parcel|envelope|box)\w*)",
         needs={"sharp": 2.0, "edge": 1.0, "thin": 0.3}, avoid=_SOFT,
         designed=("blade", "blades", "teeth"), actuators=("handles",), contact="cuts through", gerund="cutting"),
    _act("screw", r"\b(screw\w*|unscrew\w*|(tighten|loosen|drive|turn|remove)\w* (a |the |some )?(\w+ )?screws?)\b",
         needs={"pointed": 0.5, "thin": 0.5, "end": 1.0}, avoid=_SOFT,
         designed=("tip",), contact="engages and turns", gerund="turning"),
    _act("turn_fastener", r"\b((tighten|loosen|turn|undo|fasten)\w* (a |the |some )?(\w+ )?(bolts?|nuts?|pipes?|fittings?))\b",
         needs={"gripping": 1.0, "rigid": 1.0, "end": 0.5, "heavy": 0.3}, avoid=_SOFT,
         designed=("jaws", "head"), contact="grips and turns", gerund="turning"),
    _act("grip", r"\b(pinch\w*|grip\w*|grab\w*|grasp\w*|clamp\w*|squeez\w*|bend\w* (a |the )?wire|pluck\w*|"
         r"pick\w* up|pull\w* out|hold (a |the )?(wire|nail|pin)|tong\w*|(flip|turn)\w* (the )?(sausages?|steaks?|meat))\b",
         needs={"gripping": 2.0, "pointed": 0.3}, avoid=_SOFT,
         designed=("jaws", "tip"), actuators=("handles", "arms"), contact="grip", gerund="gripping"),
    _act("pry", r"\b(pry\w*|pries|prise\w*|prize\w*|lever\w*|wedg\w*|pop\w* (off|open)|scrap\w*|"
         r"open\w* (the |a |an )?(\w+ )?(lid|jar|can|tin|paint can)\w*|(remove|lift)\w* (the |a )?(\w+ )?lid)\b",
         needs={"thin": 1.0, "rigid": 1.0, "flat": 0.7, "end": 1.0, "elongated": 0.5},
         avoid={"soft": 2.0, "concave": 0.5, "bulky": 0.5, "sharp": 0.3},
         designed=("tip", "blade"), contact="is wedged under and levers", gerund="prying"),
    _act("push", r"\b(push\w*|pok\w*|prod\w*|press\w* (a |the )?(\w+ )?(button|pin|key|switch)|jab\w*|tamp\w*|"
         r"insert\w*|punch\w* (a )?hole|reset\w*|make (a )?hole|pierc\w*|punctur\w*)\b",
         needs={"rigid": 1.0, "thin": 1.0, "end": 1.0, "pointed": 2.0}, avoid={"soft": 2.0, "concave": 0.3},
         designed=("tip",), contact="pushes", gerund="pushing"),
    _act("whisk", r"\b(whisk\w*|whip\w*|beat\w* (the |some |an? )?(\w+ )?(eggs?|cream|batter|egg whites?)|froth\w*)\b",
         needs={"wire": 2.0, "end": 0.5}, designed=("wires",), contact="beats through", gerund="whisking"),
    _act("stir", r"\b(stir\w*|mix\w*|blend\w*)\b",
         needs={"end": 1.0, "elongated": 0.5, "concave": 0.4, "thin": 0.3}, avoid={"soft": 1.0, "bulky": 0.5},
         designed=("bowl", "wires"), contact="moves through", gerund="stirring"),
    _act("scoop", r"\b(scoop\w*|serv\w* (the )?(soup|stew|sauce|rice|ice cream|food|portions?)|ladl\w*|dish\w* out|"
         r"eat\w* (the |some |my )?(soup|cereal|yogh?urt|porridge|ice cream|dessert)|tast\w*|spoon\w* out|measur\w* (\w+ )?(sugar|flour|salt|spices?))\b",
         needs={"concave": 2.0, "container": 1.0}, designed=("bowl",), contact="scoops", gerund="scooping"),
    _act("eat", r"\b(eat\w*|spear\w*|skewer\w*|pick\w* (up )?(the )?food|twirl\w* (the )?(pasta|spaghetti|noodles))\b",
         needs={"pointed": 1.0, "mouth": 0.5}, designed=("tines", "bowl"), contact="picks up", gerund="eating"),
    _act("pour", r"\b(pour\w*|fill\w* (a |the |my )?(glass|cup|mug|pot|bowl)|decant\w*|water\w* (the )?(plants?|flowers?|garden)|"
         r"serv\w* (the )?(tea|coffee|wine|water|drinks?))\b",
         needs={"opening": 2.0, "emitter": 1.0}, designed=("spout", "neck", "rim"), contact="lets the liquid flow out",
         gerund="pouring"),
    _act("drink", r"\b(drink\w*|sip\w*|have (a |some )?(coffee|tea|water|drink|cocoa|soup)|take a (sip|drink))\b",
         needs={"mouth": 2.0, "opening": 1.0}, designed=("rim",), contact="touches the lips", gerund="drinking"),
    _act("cook", r"\b(cook\w*|fry\w*|fried|saut\w*|sear\w*|grill\w*|toast\w*|make (an? |some )?(pancakes?|omelet\w*|eggs?|breakfast|stir fry)|"
         r"boil\w*|heat\w* (up )?(the |some )?(water|milk|soup|oil|food))\b",
         needs={"broad": 1.0, "container": 1.0, "hot": 1.0, "flat": 0.3}, avoid={"removable": 1.0},
         designed=("body", "cooking surface"), contact="holds the food over the heat", gerund="cooking"),
    _act("spray", r"\b(spray\w*|mist\w*|spritz\w*|spray clean|squirt\w*)\b",
         needs={"emitter": 2.0}, designed=("nozzle",), actuators=("trigger",), contact="sprays toward", gerund="spraying"),
    _act("staple", r"\b(stapl\w*|bind\w* (the )?(papers?|pages?|sheets?)|fasten\w* (the )?(papers?|pages?|sheets?))\b",
         needs={"actuator": 0.5, "broad": 0.5}, designed=("upper arm", "base"), actuators=("upper arm",),
         contact="press the staple through", gerund="stapling"),
    _act("brush", r"\b(brush\w*|scrub\w*|clean\w* (my |the |his |her |your )?teeth|sweep\w*|dust\w*)\b",
         needs={"bristles": 2.0}, designed=("brush head", "bristles"), contact="brushes", gerund="brushing"),
    _act("paint", r"\b(paint\w*|varnish\w*|glaz\w*|(apply|spread)\w* (the )?(glue|paint|varnish|glaze)|coat\w*)\b",
         needs={"bristles": 2.0, "soft": 0.5}, designed=("bristles", "brush head"), contact="spreads the paint on",
         gerund="painting"),
    _act("comb", r"\b(comb\w*|detangl\w*)\b", needs={"edge": 1.0, "thin": 1.0}, designed=("teeth",), contact="runs through",
         gerund="combing"),
    _act("write", r"\b(writ\w*|draw\w*|sign\w*|sketch\w*|mark\w*|scribbl\w*)\b", needs={"pointed": 1.0},
         designed=("tip",), contact="marks", gerund="writing"),
    _act("shelter", r"\b(rain|shelter\w*|stay dry|keep (me |myself )?dry|shade\w*|sun\b|shield\w*)\b",
         needs={"cover": 1.0, "broad": 1.0}, designed=("canopy",), contact="shields the person from", gerund="sheltering"),
    _act("spread", r"\b(spread\w* (the |some )?(butter|jam|cream|frosting|icing|peanut butter)|butter\w* (the )?(bread|toast)|"
         r"flip\w* (the |a )?(pancakes?|burgers?|eggs?|omelet\w*)|lift\w* (the |a )?(cookies?|eggs?))\b",
         needs={"flat": 1.0, "thin": 1.0, "broad": 0.5, "edge": 0.3}, avoid=_SOFT, designed=("blade",),
         contact="slides under or spreads over", gerund="spreading"),
    _act("dig", r"\b(dig\w*|shovel\w*|plant\w* (the |some )?(seeds?|bulbs?|flowers?)|scoop (the )?soil)\b",
         needs={"rigid": 1.0, "concave": 0.5, "end": 1.0, "thin": 0.5, "broad": 0.5}, avoid=_SOFT,
         designed=("blade", "bowl"), contact="digs into", gerund="digging"),
    _act("roll", r"\b(roll\w* (out )?(the |some )?(\w+ )?(dough|pastry|fondant)|flatten\w* (the )?(\w+ )?(dough|pastry))\b",
         needs={"bulky": 1.0, "elongated": 1.0, "broad": 0.5}, designed=("barrel",), actuators=("handles",),
         contact="rolls over", gerund="rolling"),
    _act("contain", r"\b(hold\w* (the |my |some )?(pens?|pencils?|flowers?|water|coins?|brushes)|store\w*|collect\w* (rain|water)|keep (the )?\w+ in)\b",
         needs={"container": 2.0}, designed=("body", "bowl"), contact="holds", gerund="holding"),
    _act("weigh_down", r"\b(weigh\w* down|hold\w* down (the )?(papers?|pages?|map)|paperweight|prop\w* (open|up))\b",
         needs={"heavy": 1.0, "bulky": 1.0, "broad": 0.5}, avoid=_SOFT, designed=("base", "body"),
         contact="rests on", gerund="weighing down"),
    _act("uncork", r"\b(uncork\w*|open\w* (the |a )?(wine|bottle of wine)|remove\w* (the )?cork)\b",
         needs={"pointed": 1.0, "thin": 0.5}, designed=("worm",), contact="twists into", gerund="uncorking"),
)


def match_actions(task: str, nouns: Iterable[str] = ()) -> list[tuple[Action, str]]:
    """Actions whose verb pattern occurs in the task text, with the matched phrase.

    A match is skipped where its word is a noun: an agent/instrument noun built on the verb ("sprayer",
    "drawer", "cutter": the word minus "-er"/"-r" matches the same pattern), or one of ``nouns`` (the
    object's own names) after a determiner ("put the hammer away")."""
    t = _norm(task)
    nouns = {_norm(n) for n in nouns}
    out = []
    for a in ACTIONS:
        for m in re.finditer(a.pattern, t):
            word = m.group(0).split()[0]
            k = 3 if word.endswith(("ers", "ors")) else 2 if word.endswith(("er", "or")) else 0
            if k and len(word) - k >= 3 and re.fullmatch(a.pattern, word[:-k]):
                continue
            before = t[: m.start()].split()
            if word in nouns and before and before[-1] in _DETERMINERS:
                continue
            out.append((a, m.group(0)))
            break
    return out


_DETERMINERS = frozenset("the a an my your its his her our their this that these those some".split())


# ------------------------------------------------------------------------------------------------
# object categories


@dataclass(frozen=True)
class Category:
    name: str
    nouns: tuple[str, ...]  # head nouns (an object name ending in one of them belongs here)
    parts: tuple[str, ...]
    shape: dict[str, dict[str, float]] = field(default_factory=dict)  # part -> property overrides


CATEGORIES: tuple[Category, ...] = (
    Category("striking tool", ("hammer", "mallet", "sledgehammer", "gavel", "meat tenderizer"), ("handle", "head")),
    Category("axe", ("axe", "hatchet", "pickaxe", "ax"), ("handle", "head"), {"head": {"sharp": 1.0, "edge": 1.0}}),
    Category("wrench", ("wrench", "spanner"), ("handle", "head")),
    Category("bladed tool", ("knife", "saw", "chisel", "cleaver", "scalpel", "machete", "razor", "box cutter", "utility knife",
                             "sword", "dagger", "scraper", "putty knife"), ("handle", "blade")),
    Category("flat turner", ("spatula", "turner", "trowel", "palette knife", "cake server", "shovel", "spade"),
             ("handle", "blade")),
    Category("driver", ("screwdriver", "awl", "nail set", "punch", "ice pick", "skewer"), ("handle", "shaft", "tip"),
             {"handle": {"bulky": 0.9, "thin": 0.2, "flat": 0.0}}),
    Category("spoon-like", ("spoon", "ladle", "scoop", "teaspoon", "tablespoon", "dipper", "measuring spoon"),
             ("handle", "bowl"), {"handle": {"thin": 1.0, "flat": 0.8, "bulky": 0.0, "blunt": 0.5}}),
    Category("fork-like", ("fork", "rake", "pitchfork", "carving fork"), ("handle", "tines"),
             {"handle": {"thin": 1.0, "flat": 0.7, "bulky": 0.0}}),
    Category("whisk", ("whisk", "egg beater"), ("handle", "wires")),
    Category("brush", ("toothbrush", "hairbrush", "scrub brush", "nail brush", "dish brush", "broom", "brush"),
             ("handle", "brush head"), {"handle": {"thin": 1.0, "bulky": 0.0}}),
    Category("paintbrush", ("paintbrush", "paint brush", "pastry brush", "basting brush", "makeup brush"),
             ("handle", "ferrule", "bristles"), {"handle": {"thin": 1.0, "bulky": 0.0}}),
    Category("comb", ("comb",), ("handle", "teeth")),
    Category("pan", ("pan", "skillet", "wok", "frying pan", "saucepan", "griddle"), ("handle", "body"),
             {"body": {"hot": 1.0, "flat": 0.8, "end": 1.0}}),
    Category("pouring vessel", ("kettle", "teapot", "jug", "pitcher", "watering can", "coffee pot", "gravy boat", "carafe"),
             ("handle", "body", "spout", "lid"), {"body": {"hot": 0.5}}),
    Category("cup with handle", ("mug", "teacup", "cup with handle", "stein", "tankard"), ("body", "handle", "rim")),
    Category("cup", ("cup", "glass", "tumbler", "beaker", "goblet", "wine glass"), ("body", "rim")),
    Category("bottle", ("bottle", "flask", "vial", "canteen", "thermos"), ("cap", "neck", "body")),
    Category("jar", ("jar", "tin", "canister", "container", "box", "tub"), ("lid", "body")),
    Category("spraying bottle", ("spraying bottle", "spray bottle", "sprayer", "mister", "plant mister"),
             ("nozzle", "trigger", "body")),
    Category("hinged gripper", ("plier", "pliers", "pincer", "pincers", "wire cutter", "nutcracker", "crimper"),
             ("handles", "pivot", "jaws")),
    Category("hinged cutter", ("scissor", "scissors", "shears", "secateurs", "pruner", "clippers"),
             ("handles", "pivot", "blades")),
    Category("tongs", ("tongs", "tong", "tweezers", "forceps", "chopsticks"), ("handles", "hinge", "tips")),
    Category("press", ("stapler", "hole punch", "puncher", "garlic press"), ("base", "upper arm")),
    Category("umbrella", ("umbrella", "parasol"), ("handle", "shaft", "canopy")),
    Category("writing tool", ("pen", "pencil", "marker", "crayon", "highlighter", "stylus"), ("barrel", "tip", "cap"),
             {"barrel": {"hand_bonus": 0.5}}),
    Category("rolling pin", ("rolling pin", "roller"), ("handles", "barrel")),
    Category("corkscrew", ("corkscrew", "wine opener"), ("handle", "worm")),
)

_GENERIC_PARTS = ("handle", "working end")


def find_category(object_name: str) -> Category | None:
    """The category whose head noun the object name ends with (longest match), else one it contains."""
    n = _norm(object_name)
    words = n.split()
    sing = " ".join(words[:-1] + [_singular(words[-1])]) if words else n
    best: tuple[int, Category] | None = None
    for cat in CATEGORIES:
        for noun in cat.nouns:
            for cand in (n, sing, n.replace(" ", "")):
                if cand == noun or cand.endswith(" " + noun) or (cand.endswith(noun) and len(noun) >= 4):
                    if best is None or len(noun) > best[0]:
                        best = (len(noun), cat)
    if best is None:
        for cat in CATEGORIES:
            for noun in cat.nouns:
                if re.search(rf"\b{re.escape(noun)}s?\b", n):
                    if best is None or len(noun) > best[0]:
                        best = (len(noun), cat)
    return best[1] if best else None


def infer_parts(object_name: str) -> list[str]:
    """A plausible part list for an object from its category (generic handle + working end otherwise)."""
    cat = find_category(object_name)
    return list(cat.parts if cat else _GENERIC_PARTS)


# ------------------------------------------------------------------------------------------------
# reasoning


@dataclass
class PartView:
    name: str  # the caller's spelling
    kind: PartKind
    props: dict[str, float]
    hand: float


@dataclass
class Reasoning:
    functional: list[str]
    primary: str
    human: str
    robot: str
    description: str
    actions: list[str]
    conventional: bool
    confidence: float  # margin-based, 0..1
    scores: dict[str, dict[str, float]]
    explanation: list[str]
    understood: bool = True  # False: the task was not understood and the answer is the object's default
    understanding: str = ""  # why not
    structure: dict = field(default_factory=dict)  # what the task reader found (task_structure)


def _views(object_name: str, parts: Iterable[str]) -> list[PartView]:
    cat = find_category(object_name)
    out = []
    for p in parts:
        kind = part_kind(p)
        props = dict(kind.props)
        hand = kind.hand
        if cat is not None:
            over = cat.shape.get(kind.name, {}) or cat.shape.get(_norm(p), {})
            hand += over.get("hand_bonus", 0.0)
            props.update({k: v for k, v in over.items() if k != "hand_bonus"})
        out.append(PartView(p, kind, props, hand))
    return out


def _is(view: PartView, names: Iterable[str]) -> bool:
    return view.kind.name in names or _norm(view.name) in names


def _functional_scores(views: list[PartView], actions: list[Action]) -> dict[str, float]:
    scores = {}
    for v in views:
        s = 0.0
        for a in actions:
            s += 3.0 if _is(v, a.designed) else 0.0
            s += sum(w * v.props.get(p, 0.0) for p, w in a.needs.items())
            s -= sum(w * v.props.get(p, 0.0) for p, w in a.avoid.items())
        scores[v.name] = s
    return scores


#: weight of the prior "the part least made for the hand is the working end" in the contact-part score
PRIOR_WORKING_END = 0.8
#: human-part penalty for a part the task says is hot, damaged, detached or dirty (the hand does not take it)
CONDITION_PENALTY = 2.5
#: human-part penalty for an unfamiliar part name that may be sharp (never the human part without a reason)
UNKNOWN_SHARP_PENALTY = 1.0
#: robot-part penalties: the part the task works on, a detached part, a damaged one
ROBOT_TARGET_PENALTY = 1.0
#: human-part bonus for the part the task says the object is held by ("carry it by the handle")
HELD_BONUS = 3.0
ROBOT_CONDITION_PENALTY = {"detached": 1.5, "damaged": 0.3}
_COND_WORD = {"hot": "hot", "damaged": "damaged", "detached": "loose", "dirty": "dirty", "sharp": "sharp"}


def _rank_key(score: float, v: PartView) -> tuple:
    """Order by score, ties broken by what is known about the part, then by its name — never by list order."""
    return (round(score, 9), v.props.get("unknown", 0.0) == 0.0, v.kind.size, -v.kind.pos, v.name)


def _best(views: list[PartView], score: dict[str, float]) -> PartView:
    return max(views, key=lambda v: _rank_key(score[v.name], v))


def _main_part(views: list[PartView]) -> PartView:
    """The object's main part (what "the back of the pan" or "the bottle" means): the bulkiest known part."""
    return max(views, key=lambda v: (v.props.get("bulky", 0.0) + v.props.get("broad", 0.0) + v.kind.size, -v.kind.pos, v.name))


def reason(
    object_name: str,
    task: str,
    parts: list[str],
    contact_bonus: dict[str, float] | None = None,
    human_bonus: dict[str, float] | None = None,
) -> Reasoning:
    """Task reasoning from general knowledge and the task's structure; see the module docstring.

    ``contact_bonus`` / ``human_bonus``: extra score per part name (e.g. a helper LLM's vote) added to the
    knowledge's contact-part and human-part scores.
    """
    from llm_handover.llm.offline.task_structure import read_task

    views = _views(object_name, parts)
    by_name = {v.name: v for v in views}
    cat = find_category(object_name)
    ts = read_task(object_name, task, parts, {v.name: v.kind.name for v in views}, cat.nouns if cat else ())
    why: list[str] = list(ts.notes)
    # the action: the first clause (not a condition statement) with a known verb
    matched: list[tuple[Action, str]] = []
    task_clause = ""
    if ts.readable:
        for clause in ts.action_clauses or ts.clauses:
            m = match_actions(clause, ts.object_forms)
            if m and not task_clause:
                task_clause = clause
            matched += [x for x in m if x[0].name not in {a.name for a, _ in matched}]
    if not task_clause:
        task_clause = ts.task_clause
    instrument = None
    if ts.instrument == "\0object":
        instrument = _main_part(views)
    elif ts.instrument:
        instrument = by_name[ts.instrument]
    target = by_name[ts.target] if ts.target else (_main_part(views) if ts.target_is_object else None)
    held = by_name[ts.held] if ts.held and ts.readable else None
    if held is not None and held is (instrument or target):
        held = None
    conditions = dict(ts.conditions) if ts.readable else {}
    understood, understanding = True, ""
    if not ts.readable:
        understood, understanding = False, ts.notes[-1] if ts.notes else "the task could not be read"
        matched, instrument, target = [], None, None
    elif ts.no_use and instrument is None and ts.held is None:
        understood = False
        understanding = f"the task ({ts.verb!r} the {object_name}) moves or stores the object and does not need its use"
        matched, target = [], None
    elif not matched and instrument is None and target is None and ts.held is None:
        understood = False
        understanding = f"no known task verb in {task_clause!r}" if task_clause else "the task names no action"
    undecided = None
    if not understood:
        why.append(f"not understood: {understanding}; answering with the {object_name}'s default")
    actions = [a for a, _ in matched]
    if matched:
        why.append("task verbs: " + ", ".join(f"{a.name} ({phrase!r})" for a, phrase in matched))
    if instrument is not None:
        why.append(f"the task names the {instrument.name} as the part that does the work")
    if target is not None:
        why.append(f"the task works on the {object_name}'s {target.name}: it is the work site, not the tool")
    if held is not None:
        why.append(f"the task says the {object_name} is held by the {held.name}")
    for p, c in sorted(conditions.items()):
        why.append(f"the {p} is {ts.condition_words.get(p, c)} ({c}): the hand does not take it")
    # 1. the part that touches the environment (or that the task works on)
    if actions:
        fscore = _functional_scores(views, actions)
        # weak prior: the part least made for the hand is the usual working end (breaks ties, covers unknown parts)
        for v in views:
            fscore[v.name] += PRIOR_WORKING_END * (1.0 - v.hand)
    else:  # no known verb: the object is used as made -> its working end
        fscore = {v.name: (1.0 - v.hand) + 0.3 * v.props.get("end", 0.0) - 0.5 * v.props.get("removable", 0.0) for v in views}
        if instrument is None and target is None:
            why.append("no known task verb: assuming the object's usual use (its working end does the work)")
    for name, b in (contact_bonus or {}).items():
        if name in fscore:
            fscore[name] += b
    forced = instrument or target
    if forced is not None:  # the task said which part does the work / is worked on
        fscore[forced.name] = max(fscore.values()) + 3.0
    ranked = sorted(views, key=lambda v: _rank_key(fscore[v.name], v), reverse=True)
    top = fscore[ranked[0].name]
    second = fscore[ranked[1].name] if len(ranked) > 1 else 0.0
    primary = ranked[0]
    actuator_names = {n for a in actions for n in a.actuators} if target is None else set()
    # other contact parts: nearly as good, not made for the hand (a handle that could also strike is still held)
    if forced is not None:
        functional = [primary.name]
    else:
        functional = [
            v.name
            for v in ranked
            if v is primary or (fscore[v.name] > 0 and fscore[v.name] >= 0.75 * top and v.hand < 0.7 and not _is(v, actuator_names))
        ]
    functional += sorted(v.name for v in views if _is(v, actuator_names) and v.name not in functional)  # task-relevant too
    why.append(f"contact part: {primary.name} (score {top:.2f}, next {second:.2f})")
    # 2. the part the hand holds
    fmax = max(abs(top), 1e-6)
    hscore = {}
    for v in views:
        actuated = _is(v, actuator_names) and v is not primary
        s = v.hand + (1.0 if actuated else 0.0)
        if not actuated:
            if v is primary:
                s -= 3.0
            elif v.name in functional:
                s -= 0.8 * max(fscore[v.name], 0.0) / fmax
        s += 0.3 * abs(v.kind.pos - primary.kind.pos)
        # safety first: a hand never takes a sharp part, even when the held part is also the contact part
        s -= 4.0 * v.props.get("sharp", 0.0) + 0.3 * v.props.get("pointed", 0.0) + 0.3 * v.props.get("small", 0.0)
        s -= 0.5 * v.props.get("hot", 0.0)
        s -= UNKNOWN_SHARP_PENALTY * v.props.get("maybe_sharp", 0.0)
        if v.name in conditions:
            s -= CONDITION_PENALTY
        if held is not None and v is held:
            s += HELD_BONUS
        hscore[v.name] = s + (human_bonus or {}).get(v.name, 0.0)
    human = _best(views, hscore)
    tied = [v for v in views if v is not human and abs(hscore[v.name] - hscore[human.name]) < 1e-9]
    ftied = [v for v in views if v is not primary and abs(fscore[v.name] - top) < 1e-9]
    if forced is None and ftied and all(v.props.get("unknown") for v in (primary, *ftied)):
        tied = [v for v in (primary, *ftied) if v is not human]
    if tied and all(v.props.get("unknown") for v in (human, *tied)):
        undecided = f"the part names {sorted([human.name, *(v.name for v in tied)])} tell nothing about which does what"
        why.append(undecided + " (tie broken by name)")
        if understood:
            understood, understanding = False, undecided
    # the held part is not also a contact part, unless the hand operates it or it is the only contact part
    functional = [f for f in functional if f != human.name or f == primary.name or _is(by_name[f], actuator_names)]
    made_for_hand = max(views, key=lambda v: (v.hand, -v.kind.pos, v.name))
    conventional = target is not None or not (
        made_for_hand is primary or (made_for_hand.name in functional and not _is(made_for_hand, actuator_names))
    )
    if not conventional:
        why.append(
            f"unconventional use: the {made_for_hand.name}, normally held, does the work, so the hand takes the {human.name}"
        )
    why.append(f"human grasp part: {human.name}")
    # 3. the part the robot holds
    rscore = {}
    for v in views:
        if v is human:
            continue
        rscore[v.name] = (
            v.kind.size
            + 0.4 * abs(v.kind.pos - human.kind.pos)
            - 0.8 * v.props.get("mouth", 0.0)
            - 0.6 * v.props.get("removable", 0.0)
            - 0.8 * v.props.get("soft", 0.0)
            - 0.5 * v.props.get("actuator", 0.0)
            - (ROBOT_TARGET_PENALTY if target is not None and v is target else 0.0)
            - ROBOT_CONDITION_PENALTY.get(conditions.get(v.name, ""), 0.0)
        )
    robot = _best([v for v in views if v is not human], rscore)
    why.append(f"robot grasp part: {robot.name} (graspable, away from the {human.name})")
    description = _describe(
        object_name, ts, task_clause, matched, primary, human, robot, functional, conventional, made_for_hand, views,
        instrument, target, conditions, understood, undecided,
    )
    hs = sorted(hscore.values(), reverse=True)
    conf = min(1.0, max(0.0, (top - second) / (abs(top) + 1e-6))) * 0.5 + min(1.0, (hs[0] - hs[1]) if len(hs) > 1 else 1.0) * 0.5
    if not understood:
        conf = min(conf, 0.1)
    return Reasoning(
        functional=functional,
        primary=primary.name,
        human=human.name,
        robot=robot.name,
        description=description,
        actions=[a.name for a in actions],
        conventional=conventional,
        confidence=round(conf, 3),
        scores={"functional": fscore, "human": hscore, "robot": rscore},
        explanation=why,
        understood=understood,
        understanding=understanding,
        structure={
            "lang": ts.lang,
            "read_as": ts.english if ts.lang != "en" else "",
            "task_clause": task_clause,
            "instrument": instrument.name if instrument is not None else None,
            "target": target.name if target is not None else None,
            "conditions": dict(sorted(conditions.items())),
        },
    )


_LANG_NAMES = {"fr": "French", "de": "German", "es": "Spanish"}


def _plural(name: str) -> bool:
    w = name.split()[-1] if name.split() else name
    return w.endswith("s") and not w.endswith(("ss", "us", "is"))


def _be(name: str) -> str:
    return "are" if _plural(name) else "is"


def _it(name: str) -> str:
    return "them" if _plural(name) else "it"


def _agree(name: str, verb_phrase: str) -> str:
    """ "cuts through" -> "cut through" after a plural subject ("the blades")."""
    if not _plural(name):
        return verb_phrase
    first, _, rest = verb_phrase.partition(" ")
    if first == "is":
        first = "are"
    elif first.endswith(("ches", "shes", "sses", "xes")):
        first = first[:-2]
    elif first.endswith("s") and not first.endswith("ss"):
        first = first[:-1]
    return f"{first} {rest}".strip()


def _describe(object_name, ts, clause, matched, primary, human, robot, functional, conventional, made_for_hand, views,
              instrument, target, conditions, understood, undecided=None) -> str:
    """Sentences about the task, built from the decisions (never the pasted input)."""
    what = re.sub(r"\b(\w+) s\b", r"\1's", clause.strip(" ,."))
    lead = ""
    if ts.lang in ("fr", "de", "es") and ts.readable:
        lead = f"Read from {_LANG_NAMES[ts.lang]} (\"{ts.text.strip()}\") as \"{what}\". "
    if not understood:
        if not ts.readable:
            s = f"I cannot read this task (\"{ts.text.strip()[:60]}\"), so I assume the {object_name}'s usual use: "
        elif ts.no_use:
            s = f"{lead}Moving or storing the {object_name} ({what}) does not need its use, so I give the usual answer: "
        elif not what:
            s = f"The task names no action, so I assume the {object_name}'s usual use: "
        elif what.split()[0] in _DETERMINERS or not matched and instrument is None and target is None and undecided is None:
            s = f"{lead}I find no verb I know in \"{what}\", so I assume the {object_name}'s usual use: "
        else:
            s = f"{lead}The part names do not tell which part to hold ({undecided}), so I assume the {object_name}'s usual use: "
        s += f"the {primary.name} {_be(primary.name)} its working end"
    elif target is not None:
        s = (f"{lead}The {object_name} is what the task works on ({what}): the {target.name} is the work site and must "
             f"stay free for the work")
    elif matched:
        a = matched[0][0]
        tgt = _target(clause, matched[0][1])
        contact = f"the {'end of the ' if human is primary else ''}{primary.name} {_agree(primary.name, a.contact)}"
        if tgt and a.name not in ("pour", "drink", "cook", "staple"):
            contact += f" the {tgt}"
        tool = "" if re.search(r"\b(with|using|by)\b", what) else f" with the {object_name}"
        s = f"{lead}After the handover the person will {what}{tool}: {contact}"
        if instrument is not None:
            s += f" (the task names the {instrument.name} as the part to use)"
    else:  # an instrument named, verb unknown
        s = f"{lead}After the handover the person will {what}: the task names the {primary.name} as the part that does the work"
    others = [f for f in functional if f != primary.name]
    if others:
        s += f" (the {' and the '.join(others)} also take part)"
    actuators = {n for a, _ in matched for n in a.actuators}
    if target is None and (human.kind.name in actuators or _norm(human.name) in actuators):
        s += f", while the person's hand holds and operates the {human.name}."
    else:
        s += f", while the person's hand holds the {human.name}."
    for p in sorted(p for p in conditions if p != human.name):
        s += f" The {p} {_be(p)} {ts.condition_words.get(p) or _COND_WORD[conditions[p]]}, so the hand does not take {_it(p)}."
    if human.name in conditions:
        s += (f" The {human.name} {_be(human.name)} {ts.condition_words.get(human.name) or _COND_WORD[conditions[human.name]]},"
              f" but the other parts are unsafe or unfit to hold.")
    elif human is primary:
        s += f" The hand stays on the {human.name} because the other parts are unsafe or unfit to hold."
    elif not conventional and target is None:
        s += (
            f" This is not the usual use of the {object_name}: the {made_for_hand.name} that is normally held does the "
            f"work, so the person holds the {human.name} instead."
        )
    removable = [v.name for v in views if v.props.get("removable", 0) > 0.5 and v.name not in (human.name, robot.name)]
    if removable and matched and matched[0][0].name == "pour":
        s += f" The {removable[0]} comes off first."
    s += f" The robot therefore grasps the {robot.name}, leaving the {human.name} free for the person to take."
    return s


_STOP = {"a", "an", "the", "my", "some", "to", "it", "with", "of", "in", "into", "on", "for", "and", "i", "me", "need", "want"}


def _target(task: str, phrase: str) -> str:
    """The object of the verb: the words after the matched verb phrase up to an instrument phrase (no
    articles), else the task's last content word that is not the verb itself, else "target"."""
    t = _norm(task)
    p = _norm(phrase)
    i = t.find(p)
    rest = t[i + len(p) :].split() if i >= 0 else []
    words = []
    for w in rest:
        if w in ("with", "using", "by"):
            break
        if w not in _STOP:
            words.append(w)
    words = words[:3]
    if not words:
        ph = [w for w in p.split()[1:] if w not in _STOP]
        words = ph[-2:]
    if not words:  # "play xylophone": the matched word is itself the object of another verb
        words = [p] if i > 0 else ["target"]
    return " ".join(words)

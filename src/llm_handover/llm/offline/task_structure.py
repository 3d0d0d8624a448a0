"""Reading a task's structure offline: the language, the action clause, the part named as the instrument,
the part or object the task works on, and statements about a part's condition.

General rules over the words of the task, no parser model:

* **Language.** French, German and Spanish are recognised by their function words; their words are
  lemmatised with ``simplemma`` (MIT, pure Python, dictionaries inside the wheel, no download; the
  ``nlp`` extra) and glossed into English with a small bilingual lexicon of general vocabulary
  (prepositions, articles, the verb families of :data:`~.affordance.ACTIONS`, part nouns, condition
  words). A text in no recognised language, or a foreign one without ``simplemma``, is *not understood*.
* **Clauses.** The text is split into clauses at sentence punctuation, commas, dashes and "but/so";
  politeness and intention preambles ("hand me the mug", "I'd like to", "anyway") are dropped. The task
  clause is the one whose verb is known; the others may state conditions.
* **Part mentions.** A listed part name (singular or plural), or the canonical name of its kind
  ("handle" for a part called "grip"), or the object's own name (meaning its main body).
* **Instrument.** A part inside "with / using / by / use … to" phrases, "the <part> end", "the back /
  flat / side / end of the <part>".
* **Condition.** A part followed in its clause by "is / are / 's (too / very / still …) <condition>" or
  preceded by the condition adjective: hot, damaged (cracked, broken, …), detached (loose, came off,
  wobbles, …), dirty (sticky, greasy, wet, …); "has … on it", "covered in …".
* **Target.** A part (or the object) the task's verb works on: the object of a maintenance verb
  (glue, repair, sand, sharpen, paint, clean, …), a part named with "of the <object>" / "<object>'s"
  outside an instrument phrase, or "it" after a condition statement.
* **No use.** Moving or storing the object (put / take / bring / carry … the object) does not need
  its use.
"""

from __future__ import annotations

import functools
import logging
import re
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

# ------------------------------------------------------------------------------------------------
# language identification by function words (general, short lists)
FUNCTION_WORDS: dict[str, frozenset[str]] = {
    "en": frozenset(
        "the a an with using to of in on into for and is are it its my your this that i me you be by from at "
        "off out up down but so please need want will can could would should must have has some these those "
        "together all our their his her them they we he she what which when then now".split()
    ),
    "fr": frozenset(
        "le la les un une des du de avec pour dans sur et est sont je tu il elle nous vous dois doit veux voudrais "
        "faut me moi mon ma mes ce cette au aux par en son sa ses pas ne lui leur l d j".split()
    ),
    "de": frozenset(
        "der die das den dem des ein eine einen einem einer mit und ist sind ich du er sie wir ihr muss möchte "
        "will kann soll zu auf in im am an für von vom zum zur mich mir mein meine meinen nicht ihn es bitte".split()
    ),
    "es": frozenset(
        "el la los las un una unos unas con para en y es son está están yo tú él ella quiero necesito debo tengo "
        "que de del al mi mis por lo le se su sus me esta este".split()
    ),
}

#: French/German/Spanish → English gloss, by lemma or word form (lower case). General vocabulary only:
#: grammar words, the verb families the affordance knowledge knows, part nouns, condition words.
GLOSS: dict[str, dict[str, str]] = {
    "fr": {
        # grammar
        "le": "the", "la": "the", "les": "the", "l": "the", "un": "a", "une": "a", "des": "some", "du": "the",
        "de": "of", "d": "of", "avec": "with", "pour": "to", "dans": "in", "sur": "on", "et": "and", "est": "is",
        "être": "be", "sont": "are", "je": "i", "j": "i", "me": "me", "moi": "me", "mon": "my", "ma": "my", "mes": "my",
        "devoir": "must", "dois": "must", "vouloir": "want to", "veux": "want to", "voudrais": "would like to",
        "falloir": "must", "faut": "must", "au": "to the", "aux": "to the", "par": "by", "en": "in", "son": "its",
        "sa": "its", "ses": "its", "trop": "too", "très": "very", "encore": "still", "mais": "but", "à": "to",
        "utiliser": "use", "cette": "this", "ce": "this", "il": "it", "elle": "it", "lui": "it", "avoir": "have",
        # verbs
        "couper": "cut", "trancher": "slice", "hacher": "chop", "découper": "carve", "scier": "saw",
        "éplucher": "peel", "tailler": "trim", "planter": "drive", "enfoncer": "drive", "clouer": "nail",
        "frapper": "hit", "taper": "tap", "cogner": "knock", "marteler": "hammer", "casser": "break",
        "visser": "screw", "dévisser": "unscrew", "serrer": "tighten", "desserrer": "loosen",
        "tourner": "turn", "saisir": "grab", "attraper": "grab", "pincer": "pinch", "tenir": "hold",
        "plier": "bend", "arracher": "pull out", "soulever": "pry", "forcer": "pry", "gratter": "scrape",
        "racler": "scrape", "ouvrir": "open", "pousser": "push", "appuyer": "press", "presser": "press",
        "enfiler": "insert", "percer": "pierce", "piquer": "poke", "fouetter": "whisk", "battre": "beat",
        "monter": "whip", "mélanger": "stir", "remuer": "stir", "touiller": "stir", "servir": "serve",
        "puiser": "scoop", "manger": "eat", "goûter": "taste", "verser": "pour", "remplir": "fill",
        "arroser": "water", "boire": "drink", "cuire": "cook", "cuisiner": "cook", "frire": "fry",
        "faire": "make", "chauffer": "heat", "bouillir": "boil", "vaporiser": "spray", "pulvériser": "spray",
        "agrafer": "staple", "brosser": "brush", "frotter": "scrub", "balayer": "sweep", "peindre": "paint",
        "peigner": "comb", "écrire": "write", "dessiner": "draw", "tartiner": "spread", "étaler": "spread",
        "retourner": "flip", "creuser": "dig", "étaler la pâte": "roll out the dough", "rouler": "roll",
        "déboucher": "uncork", "réparer": "repair", "recoller": "glue", "coller": "glue", "nettoyer": "clean",
        "laver": "wash", "rincer": "rinse", "essuyer": "wipe", "poncer": "sand", "aiguiser": "sharpen",
        "affûter": "sharpen", "huiler": "oil", "graisser": "grease", "mettre": "put", "ranger": "put away",
        "poser": "put", "apporter": "bring", "porter": "carry", "emporter": "take", "prendre": "take",
        "accrocher": "hang", "suspendre": "hang",
        # nouns
        "clou": "nail", "vis": "screw", "boulon": "bolt", "écrou": "nut", "cheville": "peg", "mur": "wall",
        "pain": "bread", "œuf": "egg", "oeuf": "egg", "eau": "water", "thé": "tea", "café": "coffee",
        "soupe": "soup", "verre": "glass", "tasse": "cup", "couvercle": "lid", "bocal": "jar", "pot": "jar",
        "bouton": "button", "trou": "hole", "dent": "teeth", "dents": "teeth", "cheveux": "hair",
        "peinture": "paint", "viande": "meat", "légume": "vegetables", "pâte": "dough", "fil": "wire",
        "plante": "plants", "fleur": "flowers", "papier": "paper", "feuille": "pages", "tiroir": "drawer",
        "manche": "handle", "poignée": "handle", "anse": "handle", "lame": "blade", "lames": "blades",
        "pointe": "tip", "bout": "end", "tête": "head", "corps": "body", "bord": "rim", "goulot": "neck",
        "col": "neck", "bouchon": "cap", "bec": "spout", "buse": "nozzle", "gâchette": "trigger",
        "mâchoire": "jaws", "mâchoires": "jaws", "tige": "shaft", "dos": "back", "côté": "side",
        # conditions
        "chaud": "hot", "chaude": "hot", "brûlant": "hot", "brûlante": "hot", "cassé": "broken",
        "cassée": "broken", "fêlé": "cracked", "fêlée": "cracked", "ébréché": "chipped", "ébréchée": "chipped",
        "abîmé": "damaged", "abîmée": "damaged", "branlant": "loose", "branlante": "loose", "desserré": "loose",
        "collant": "sticky", "collante": "sticky", "gras": "greasy", "grasse": "greasy", "mouillé": "wet",
        "mouillée": "wet", "sale": "dirty", "glissant": "slippery", "glissante": "slippery",
    },
    "de": {
        "der": "the", "die": "the", "das": "the", "den": "the", "dem": "the", "des": "of the", "ein": "a",
        "eine": "a", "einen": "a", "einem": "a", "einer": "a", "mit": "with", "und": "and", "ist": "is",
        "sein": "be", "sind": "are", "ich": "i", "mich": "me", "mir": "me", "mein": "my", "meine": "my",
        "meinen": "my", "müssen": "must", "muss": "must", "möchte": "would like to", "mögen": "like to",
        "wollen": "want to", "will": "want to", "sollen": "should", "zu": "to", "auf": "on", "in": "in",
        "im": "in the", "am": "at the", "an": "at", "für": "for", "von": "of", "vom": "of the", "zum": "to the",
        "zur": "to the", "ihn": "it", "es": "it", "sie": "it", "bitte": "please", "sehr": "very", "zu heiß": "too hot",
        "noch": "still", "aber": "but", "benutzen": "use", "verwenden": "use", "nehmen": "take", "haben": "have",
        # verbs
        "schneiden": "cut", "aufschneiden": "slice", "hacken": "chop", "zerschneiden": "cut", "sägen": "saw",
        "schälen": "peel", "schnitzen": "carve", "schlagen": "hit", "einschlagen": "drive in", "klopfen": "tap",
        "hämmern": "hammer", "nageln": "nail", "hauen": "hit", "schrauben": "screw", "festziehen": "tighten",
        "anziehen": "tighten", "lösen": "loosen", "drehen": "turn", "greifen": "grab", "packen": "grab",
        "kneifen": "pinch", "halten": "hold", "biegen": "bend", "herausziehen": "pull out", "hebeln": "lever",
        "aufhebeln": "pry open", "kratzen": "scrape", "schaben": "scrape", "öffnen": "open", "aufmachen": "open",
        "drücken": "press", "drücke": "press", "drück": "press", "schieben": "push", "stoßen": "push",
        "stechen": "poke", "stecken": "insert", "schlagen sahne": "whip cream", "verquirlen": "whisk",
        "rühren": "stir", "umrühren": "stir", "mischen": "mix", "servieren": "serve", "schöpfen": "scoop",
        "essen": "eat", "probieren": "taste", "gießen": "pour", "eingießen": "pour", "einschenken": "pour",
        "füllen": "fill", "trinken": "drink", "kochen": "cook", "braten": "fry", "erhitzen": "heat",
        "sprühen": "spray", "heften": "staple", "tackern": "staple", "bürsten": "brush", "putzen": "clean",
        "schrubben": "scrub", "fegen": "sweep", "kehren": "sweep", "malen": "paint", "streichen": "paint",
        "kämmen": "comb", "schreiben": "write", "zeichnen": "draw", "schmieren": "spread", "wenden": "flip",
        "graben": "dig", "ausrollen": "roll out", "rollen": "roll", "entkorken": "uncork", "reparieren": "repair",
        "kleben": "glue", "reinigen": "clean", "waschen": "wash", "spülen": "rinse", "abwischen": "wipe",
        "wischen": "wipe", "schleifen": "sand", "schärfen": "sharpen", "ölen": "oil", "fetten": "grease",
        "legen": "put", "stellen": "put", "wegräumen": "put away", "bringen": "bring", "tragen": "carry",
        "hängen": "hang", "aufhängen": "hang",
        # nouns
        "nagel": "nail", "schraube": "screw", "bolzen": "bolt", "mutter": "nut", "dübel": "dowel", "dübeln": "dowel",
        "wand": "wall", "brot": "bread", "ei": "egg", "eier": "eggs", "wasser": "water", "tee": "tea",
        "kaffee": "coffee", "suppe": "soup", "glas": "glass", "tasse": "cup", "deckel": "lid", "glas deckel": "lid",
        "knopf": "button", "taste": "button", "loch": "hole", "zahn": "teeth", "zähne": "teeth", "haar": "hair",
        "haare": "hair", "farbe": "paint", "fleisch": "meat", "teig": "dough", "draht": "wire", "pflanze": "plants",
        "blume": "flowers", "papier": "paper", "schublade": "drawer",
        "griff": "handle", "stiel": "handle", "henkel": "handle", "heft": "handle", "klinge": "blade",
        "schneide": "blade", "spitze": "tip", "ende": "end", "kopf": "head", "körper": "body", "rand": "rim",
        "hals": "neck", "kappe": "cap", "verschluss": "cap", "tülle": "spout", "schnabel": "spout", "düse": "nozzle",
        "abzug": "trigger", "backe": "jaws", "backen": "jaws", "schaft": "shaft", "rücken": "back", "seite": "side",
        # conditions
        "heiß": "hot", "gebrochen": "broken", "brechen": "break", "kaputt": "broken", "zerbrochen": "broken",
        "gesprungen": "cracked", "angeschlagen": "chipped", "beschädigt": "damaged", "locker": "loose",
        "wackelig": "loose", "lose": "loose", "klebrig": "sticky", "fettig": "greasy", "ölig": "oily",
        "nass": "wet", "schmutzig": "dirty", "dreckig": "dirty", "rutschig": "slippery",
    },
    "es": {
        "el": "the", "la": "the", "los": "the", "las": "the", "un": "a", "una": "a", "unos": "some",
        "unas": "some", "con": "with", "para": "to", "en": "in", "y": "and", "es": "is", "ser": "be",
        "son": "are", "está": "is", "estar": "be", "están": "are", "yo": "i", "querer": "want to",
        "quiero": "want to", "necesitar": "need to", "necesito": "need to", "deber": "must", "debo": "must",
        "tener": "have", "tengo": "have", "que": "to", "de": "of", "del": "of the", "al": "to the", "mi": "my",
        "mis": "my", "por": "by", "lo": "it", "la ": "it", "le": "it", "su": "its", "sus": "its", "me": "me",
        "muy": "very", "demasiado": "too", "todavía": "still", "aún": "still", "pero": "but",
        "usar": "use", "utilizar": "use", "esta": "this", "este": "this",
        # verbs
        "cortar": "cut", "rebanar": "slice", "picar": "chop", "trinchar": "carve", "serrar": "saw",
        "pelar": "peel", "podar": "prune", "clavar": "nail", "golpear": "hit", "martillar": "hammer",
        "romper": "break", "atornillar": "screw", "desatornillar": "unscrew", "apretar": "tighten",
        "aflojar": "loosen", "girar": "turn", "agarrar": "grab", "coger": "grab", "pellizcar": "pinch",
        "sujetar": "hold", "doblar": "bend", "arrancar": "pull out", "sacar": "pull out", "palanquear": "pry",
        "raspar": "scrape", "rascar": "scrape", "abrir": "open", "empujar": "push", "pulsar": "press",
        "presionar": "press", "apretar el botón": "press the button", "meter": "insert", "insertar": "insert",
        "pinchar": "poke", "perforar": "pierce", "batir": "whisk", "montar": "whip", "remover": "stir",
        "revolver": "stir", "mezclar": "mix", "servir": "serve", "comer": "eat", "probar": "taste",
        "verter": "pour", "echar": "pour", "llenar": "fill", "regar": "water", "beber": "drink",
        "tomar": "drink", "cocinar": "cook", "freír": "fry", "freir": "fry", "hervir": "boil",
        "calentar": "heat", "rociar": "spray", "pulverizar": "spray", "grapar": "staple", "cepillar": "brush",
        "fregar": "scrub", "barrer": "sweep", "pintar": "paint", "peinar": "comb", "escribir": "write",
        "dibujar": "draw", "untar": "spread", "voltear": "flip", "cavar": "dig", "amasar": "roll out",
        "estirar": "roll out", "descorchar": "uncork", "reparar": "repair", "arreglar": "fix", "pegar": "glue",
        "limpiar": "clean", "lavar": "wash", "enjuagar": "rinse", "secar": "dry", "lijar": "sand",
        "afilar": "sharpen", "aceitar": "oil", "engrasar": "grease", "poner": "put", "guardar": "put away",
        "llevar": "carry", "traer": "bring", "colgar": "hang",
        # nouns
        "clavo": "nail", "tornillo": "screw", "perno": "bolt", "tuerca": "nut", "taco": "dowel",
        "pared": "wall", "pan": "bread", "huevo": "egg", "agua": "water", "té": "tea", "café": "coffee",
        "sopa": "soup", "vaso": "glass", "taza": "cup", "tapa": "lid", "tapadera": "lid", "frasco": "jar",
        "tarro": "jar", "botón": "button", "agujero": "hole", "diente": "teeth", "dientes": "teeth",
        "pelo": "hair", "pintura": "paint", "carne": "meat", "masa": "dough", "alambre": "wire",
        "planta": "plants", "flor": "flowers", "papel": "paper", "cajón": "drawer",
        "mango": "handle", "asa": "handle", "empuñadura": "handle", "hoja": "blade", "filo": "blade",
        "punta": "tip", "extremo": "end", "cabeza": "head", "cuerpo": "body", "borde": "rim", "cuello": "neck",
        "tapón": "cap", "pico": "spout", "boquilla": "nozzle", "gatillo": "trigger", "mandíbula": "jaws",
        "vástago": "shaft", "espalda": "back", "lado": "side",
        # conditions
        "caliente": "hot", "roto": "broken", "rota": "broken", "rotos": "broken", "rotas": "broken",
        "agrietado": "cracked", "agrietada": "cracked", "desportillado": "chipped", "desportillada": "chipped",
        "dañado": "damaged", "dañada": "damaged", "suelto": "loose", "suelta": "loose", "flojo": "loose",
        "floja": "loose", "pegajoso": "sticky", "pegajosa": "sticky", "grasiento": "greasy",
        "grasienta": "greasy", "mojado": "wet", "mojada": "wet", "sucio": "dirty", "sucia": "dirty",
        "resbaladizo": "slippery", "resbaladiza": "slippery",
    },
}

#: multi-word instrument phrases, rewritten before word-by-word glossing
_PHRASES: dict[str, tuple[tuple[str, str], ...]] = {
    "fr": ((r"\bà l'aide (?:de la|du|de l'|des|de)\s*", "avec le "), (r"\ben (?:utilisant|se servant de)\b", "avec")),
    "de": ((r"\bmithilfe (?:des|der|von)\b", "mit dem"), (r"\bmit hilfe (?:des|der|von)\b", "mit dem")),
    "es": ((r"\b(?:usando|utilizando|empleando)\b", "con"), (r"\bpor medio (?:del|de la)\b", "con el")),
}

#: condition words (English) → condition class
CONDITIONS: dict[str, str] = {}
for _cls, _words in {
    "hot": "hot burning scalding boiling steaming sizzling",
    "damaged": "cracked broken chipped split splintered damaged bent snapped fractured worn frayed",
    "detached": "loose wobbly wobbles wobble wobbling detached missing",
    "dirty": "sticky greasy oily slippery slimy wet dirty filthy muddy dusty bloody rusty covered coated "
    "smeared soaked buttery",
    "sharp": "sharp jagged razor",
}.items():
    for _w in _words.split():
        CONDITIONS[_w] = _cls
_DETACH_PHRASES = re.compile(r"\b(came|comes|come|fell|falls|fallen|has come|broke|broken) off\b")

#: verbs whose object is worked *on* (the object is the target, not the tool)
MAINTAIN = frozenset(
    "repair fix mend glue reglue stick attach reattach tape wrap sand file polish sharpen hone whet oil grease "
    "lubricate clean wash rinse wipe dry dust paint repaint varnish stain carve engrave decorate label peel tighten "
    "adjust replace disinfect sterilize sterilise descale restore refinish scrub inspect".split()
)
#: verbs that hold the object: "<verb> it by/at the <part>" names the part the hand takes
HOLD = frozenset("hold holding grab grasp take carry lift pick pass hand give grip keep bring".split())
#: verbs that move or store the object without using it
NO_USE = frozenset("put place take bring carry move store stow pass give hand return keep leave tidy pack set".split())
_LOCATIVE = frozenset("end back flat side bottom top front underside base tip edge heel butt".split())
_DETS = frozenset("the a an my your its his her our their this that these those some".split())
_PREAMBLE = re.compile(
    r"^(?:(?:please|ok|okay|so|then|now|anyway|careful|hey|well|and|but|also|oh)\b[\s,]*"
    r"|(?:could|can|would|will) you (?:please )?(?:hand|pass|give) me (?:the |that |this |a |my )?\w+(?: \w+)?\b[\s,]*"
    r"|(?:hand|pass|give) me (?:the |that |this |a |my )?\w+(?: \w+)?\b(?: please)?[\s,]*"
    r"|i (?:need|want|have|would like|d like|must|am going|m going|will|ll|should|wish) (?:to )?"
    r"|i (?:must|should|can|will|ll)\b\s*"
    r"|let me |i d like |i would like |i want |i need |so (?:that )?i can |to "
    r"|(?:want|need|would like|like|must|have|should) to |must )+"
)
_CLAUSE_SPLIT = re.compile(r"\s*(?:[.;:!?]+|,|\s-+\s|\s–\s|\s—\s|\bbut\b|\bso\b|\bwhile\b|\bbecause\b)\s*")


@dataclass
class TaskStructure:
    """What the task says, in English (glossed when the task was in French, German or Spanish)."""

    text: str  # the original task text
    lang: str  # "en", "fr", "de", "es" or "unknown"
    english: str  # the normalised English text (glossed for a foreign language)
    clauses: list[str] = field(default_factory=list)
    task_clause: str = ""  # the clause carrying the action (preambles removed)
    verb: str = ""  # the task clause's first word (its verb, for an imperative)
    instrument: str | None = None  # a listed part named as what does the work
    held: str | None = None  # a listed part named as where the hand holds it ("carry it by the handle")
    target: str | None = None  # a listed part the task works on
    target_is_object: bool = False  # the object itself is what the task works on
    conditions: dict[str, str] = field(default_factory=dict)  # part -> hot | damaged | detached | dirty
    condition_words: dict[str, str] = field(default_factory=dict)  # part -> the word that said so
    no_use: bool = False  # the task moves or stores the object
    action_clauses: list[str] = field(default_factory=list)  # clauses that are not condition statements
    object_forms: list[str] = field(default_factory=list)  # how the object itself is named
    readable: bool = True
    notes: list[str] = field(default_factory=list)


def _norm(text: str) -> str:
    t = text.lower().replace("’", "'").replace("_", " ")
    t = re.sub(r"(\w)'s\b", r"\1 s", t)  # possessive kept as a token
    t = re.sub(r"\b(i)'(d|m|ll|ve)\b", r"\1 \2", t)
    t = re.sub(r"[^\w\s.,;:!?'\-–—]", " ", t)
    t = t.replace("'", " ")
    return " ".join(t.split())


def detect_language(text: str) -> tuple[str, dict[str, int]]:
    """The language of a task by its function words: "en", "fr", "de", "es", or "unknown"."""
    words = re.findall(r"[^\W\d_]+", text.lower().replace("’", "'"))
    hits = {lang: sum(1 for w in words if w in fw) for lang, fw in FUNCTION_WORDS.items()}
    foreign = max(("fr", "de", "es"), key=lambda k: (hits[k], k))
    # one word shared with English ("pour", "in") is not enough on its own
    if (hits[foreign] >= 2 and hits[foreign] > hits["en"]) or (hits[foreign] == 1 and hits["en"] == 0 and len(words) >= 2):
        return foreign, hits
    if hits["en"] == 0 and any(ord(c) > 127 for w in words for c in w):
        return "unknown", hits  # letters English does not use, and no English function word
    return "en", hits


@functools.lru_cache(maxsize=1)
def _simplemma():
    try:
        import simplemma

        return simplemma
    except ImportError:  # pragma: no cover - exercised only without the nlp extra
        return None


@functools.lru_cache(maxsize=4096)
def _lemma(word: str, lang: str) -> str:
    sm = _simplemma()
    if sm is None:
        return word
    try:
        return sm.lemmatize(word, lang=lang).lower()
    except (ValueError, KeyError, TypeError):  # an unsupported word keeps its form
        return word


def gloss(text: str, lang: str) -> tuple[str, int, int]:
    """English gloss of a French/German/Spanish text, word by word (form first, then lemma).

    Returns the gloss, the number of content words and how many of them were glossed."""
    table = GLOSS[lang]
    out = []
    n_content = n_known = 0
    low = text.lower().replace("’", "'")
    for pat, rep in _PHRASES.get(lang, ()):
        low = re.sub(pat, rep, low)
    toks = re.findall(r"[^\W\d_]+|[.,;:!?]", low)
    pending_it = False
    for i, tok in enumerate(toks):
        if not tok.isalpha():
            out.append(tok)
            continue
        nxt = toks[i + 1] if i + 1 < len(toks) else ""
        if lang == "fr" and tok in ("le", "la", "les", "l") and nxt.endswith(("er", "ir", "re")) and _lemma(nxt, lang) == nxt:
            pending_it = True  # an object pronoun before an infinitive: "je veux la recoller" -> glue it
            continue
        g = table.get(tok)
        if g is None and tok not in FUNCTION_WORDS[lang]:  # the dictionary loads once per language, on first need
            lem = _lemma(tok, lang)
            g = table.get(lem)
            if g is not None and lang == "es" and tok.endswith(("la", "lo", "las", "los")) and lem.endswith("r"):
                g += " it"  # an enclitic pronoun: "pegarla" -> glue it
        if pending_it and g is not None:
            g += " it"
            pending_it = False
        if tok not in FUNCTION_WORDS[lang]:
            n_content += 1
            n_known += g is not None
        out.append(g if g is not None else tok)
    text_en = " ".join(out).replace(" ,", ",").replace(" .", ".")
    if lang == "de":  # "ich will den Nagel einschlagen": the infinitive closes the clause after a modal verb
        clauses = []
        for c in re.split(r"(\s*[,.;:!?]\s*)", text_en):
            m = re.match(r"^(.*?\b(?:must|want to|would like to|like to|should|can)\b)\s+(.+?)\s+(\S+(?: in| out| up)?)$", c)
            if m and m.group(3) not in ("it",):
                c = f"{m.group(1)} {m.group(3)} {m.group(2)}"
            clauses.append(c)
        text_en = "".join(clauses)
        text_en = re.sub(r"\b(must|want to|would like to|like to|should|can) it (\w+)", r"\1 \2 it", text_en)
    return text_en, n_content, n_known


def _part_forms(part: str, kind_name: str) -> list[str]:
    """How a listed part can be named in a task: its name, singular/plural, its kind's canonical name."""
    n = " ".join(re.sub(r"[^a-z0-9 ]", " ", part.lower()).split())
    forms = {n}
    if n.endswith("s") and len(n) > 3:
        forms.add(n[:-1])
    else:
        forms.add(n + "s")
    if kind_name and kind_name != "?":
        forms.add(kind_name)
        forms.add(kind_name[:-1] if kind_name.endswith("s") else kind_name + "s")
    return sorted(forms, key=lambda f: (-len(f), f))


def _clauses(english: str) -> list[str]:
    out = []
    for c in _CLAUSE_SPLIT.split(english):
        c = c.strip(" ,")
        prev = None
        while c and c != prev:
            prev = c
            c = _PREAMBLE.sub("", c).strip(" ,")
        if c:
            out.append(c)
    return out


def read_task(
    object_name: str, task: str, parts: list[str], kinds: dict[str, str], object_nouns: tuple[str, ...] = ()
) -> TaskStructure:
    """Read ``task`` for an object with ``parts`` (``kinds``: part -> its kind's canonical name;
    ``object_nouns``: other names of the object's category, e.g. "sprayer" for a spraying bottle)."""
    lang, _hits = detect_language(task)
    ts = TaskStructure(text=task, lang=lang, english="")
    if lang in ("fr", "de", "es"):
        if _simplemma() is None:
            ts.readable = False
            ts.notes.append(f"the task is in {lang}; reading it needs the 'nlp' extra (simplemma)")
            english = task
        else:
            english, n_content, n_known = gloss(task, lang)
            ts.notes.append(f"read as {lang}: {english!r} ({n_known}/{n_content} content words glossed)")
            if n_content and n_known == 0:
                ts.readable = False
    elif lang == "unknown":
        ts.readable = False
        english = task
        ts.notes.append("the task's language is not one this reader knows (English, French, German, Spanish)")
    else:
        english = task
    ts.english = _norm(english)
    ts.clauses = _clauses(ts.english)
    _find_parts(ts, object_name, parts, kinds, object_nouns)
    return ts


def _mentions(clause: str, forms: list[str]) -> list[tuple[int, int]]:
    spans = []
    for f in forms:
        for m in re.finditer(rf"\b{re.escape(f)}\b", clause):
            spans.append((m.start(), m.end()))
    return spans


def _find_parts(
    ts: TaskStructure, object_name: str, parts: list[str], kinds: dict[str, str], object_nouns: tuple[str, ...]
) -> None:
    obj_words = [w for w in re.sub(r"[^a-z ]", " ", object_name.lower()).split() if w]
    names = {" ".join(obj_words), obj_words[-1] if obj_words else "", *(n.lower() for n in object_nouns)}
    names |= {n + "s" for n in names if n} | {n[:-1] for n in names if n.endswith("s") and len(n) > 3}
    obj_forms = sorted(names - {""}, key=lambda f: (-len(f), f))
    ts.object_forms = obj_forms
    # a kind name refers to a part only when no listed part has that exact name and one part has the kind
    by_kind: dict[str, list[str]] = {}
    for p in parts:
        by_kind.setdefault(kinds.get(p, "?"), []).append(p)
    forms: dict[str, list[str]] = {}
    for p in parts:
        k = kinds.get(p, "?")
        fs = _part_forms(p, k if len(by_kind.get(k, [])) == 1 else "")
        forms[p] = fs
    # a shorter name inside a longer listed name ("handle" in "side handle") must not match there
    def part_at(clause: str) -> list[tuple[int, int, str]]:
        found: list[tuple[int, int, str]] = []
        for p in sorted(parts, key=lambda q: (-len(q), q)):
            spans = _mentions(clause, forms[p])
            last = p.lower().split()[-1]
            if " " in p.strip():  # "toothbrush head" names the "brush head": the object's name + the part's head noun
                spans += [(m.start(), m.end()) for f in obj_forms for m in re.finditer(rf"\b{re.escape(f)} {re.escape(last)}\b", clause)]
            for s, e in spans:
                if not any(s < e2 and s2 < e for s2, e2, _ in found):
                    found.append((s, e, p))
        return sorted(found)

    instrument_votes: list[str] = []
    target_votes: list[str] = []
    prev_condition_part: str | None = None
    clause_verbs: list[str] = []
    for clause in ts.clauses:
        found = part_at(clause)
        obj_spans = [(s, e) for s, e in _mentions(clause, obj_forms) if not any(s < e2 and s2 < e for s2, e2, _ in found)]
        words = clause.split()
        verb = words[0] if words else ""
        # conditions: "<part> is (too|very|...) <cond>", "<cond> <part>", "<part> has ... on it", "<part> came off"
        for s, e, p in found:
            after = clause[e:].split()[:8]
            if after[:1] == ["of"]:  # "the handle of my mug is loose": skip the of-phrase naming the object
                k = 1
                while k < len(after) and (after[k] in _DETS or any(after[k] == f.split()[-1] for f in obj_forms)):
                    k += 1
                after = after[k:]
            before = clause[:s].split()[-2:]
            cond = None
            for i, w in enumerate(after):
                if w in CONDITIONS and (i == 0 or all(x in _COPULA for x in after[:i])):
                    cond = (CONDITIONS[w], w)
                    break
            if cond is None and _DETACH_PHRASES.match(" ".join(after[:3])):
                cond = ("detached", " ".join(after[:2]))
            if cond is None and after[:1] == ["has"] and "on it" in " ".join(after):
                cond = ("dirty", "has " + " ".join(after[1:after.index("on")]) if "on" in after else "dirty")
            if cond is None and before and before[-1] in CONDITIONS:
                cond = (CONDITIONS[before[-1]], before[-1])
            if cond is not None:
                ts.conditions[p] = cond[0]
                ts.condition_words[p] = cond[1]
                prev_condition_part = p
        first_words = {q.split()[0] for q in parts} | set(obj_forms)
        condition_clause = any(p in ts.conditions for _, _, p in found) and bool(words) and (
            words[0] in _DETS or words[0] in first_words
        )
        # instruments
        inst_here = []
        for s, e, p in found:
            pre = clause[:s].split()
            post = clause[e:].split()
            window = pre[-5:]
            is_inst = False
            if post[:1] == ["end"]:
                is_inst = True
            elif any(w in ("with", "using", "by", "at") for w in window):
                j = max(i for i, w in enumerate(window) if w in ("with", "using", "by", "at"))
                between = window[j + 1 :]
                free = [w for w in between if not (w in _DETS or w in _LOCATIVE or w == "of" or w in obj_forms)]
                if len(free) <= 2 and not any(w in ("and", "or", "then") for w in free):
                    if window[j] in ("by", "at") and any(w in HOLD for w in words[: max(1, len(pre) - len(window) + j)]):
                        if p not in ts.conditions:  # "lift the pan by its handle": the hand's part
                            ts.held = p
                    elif window[j] != "at":
                        is_inst = True
            elif "use" in window and (post[:1] == ["to"] or post[:2] == ["end", "to"] or post[:1] == ["for"]):
                is_inst = True
            if is_inst and p not in ts.conditions:
                inst_here.append(p)
        # "with the back/flat/side of the <object>": the object's main part does the work
        for s, e in obj_spans:
            pre = clause[:s].split()[-5:]
            if any(w in ("with", "using") for w in pre) and any(w in _LOCATIVE for w in pre):
                inst_here.append("\0object")
        instrument_votes += inst_here
        if condition_clause and not inst_here:
            continue
        clause_verbs.append(clause)
        # targets: parts (or the object) named in a clause whose verb works on the object
        work_on = verb in MAINTAIN or any(w in ("needs", "need") and i + 1 < len(words) and
                                          _verb_root(words[i + 1]) in MAINTAIN for i, w in enumerate(words))
        for s, e, p in found:
            if p in inst_here:
                continue
            pre = clause[:s].split()
            post = clause[e:].split()
            # "the handle of the hammer", "the hammer's handle" (normalised to "hammer s handle")
            of_object = post[:1] == ["of"] and len(post) > 2 and post[1] in _DETS and any(
                " ".join(post[2:4]).startswith(f) for f in obj_forms)
            object_s = len(pre) >= 2 and pre[-1] == "s" and pre[-2] in obj_forms
            if work_on or ((of_object or object_s) and p not in ts.conditions and not inst_here):
                target_votes.append(p)
        if work_on and not [p for _, _, p in found if p not in inst_here]:
            if obj_spans or re.search(r"\b(it|them)\b", clause):
                if prev_condition_part is not None and re.search(r"\b(it|them)\b", clause):
                    target_votes.append(prev_condition_part)
                elif obj_spans:
                    target_votes.append("\0object")
        if verb in NO_USE and (obj_spans or re.search(r"^\w+ (it|them)\b", clause)) and not found:
            ts.no_use = True
    ts.action_clauses = clause_verbs
    ts.task_clause = next((c for c in clause_verbs if c), ts.clauses[0] if ts.clauses else "")
    ts.verb = ts.task_clause.split()[0] if ts.task_clause else ""
    if instrument_votes:
        named = [v for v in instrument_votes if v != "\0object"]
        ts.instrument = named[0] if named else "\0object"
    elif target_votes:
        named = [v for v in target_votes if v != "\0object"]
        if named:
            ts.target = named[0]
        else:
            ts.target_is_object = True


_COPULA = frozenset("is are was were s still very too so really quite a bit all completely slightly getting got become "
                    "seems looks feels has been kind of".split())


def _verb_root(word: str) -> str:
    for suf in ("ing", "ed", "s"):
        if word.endswith(suf) and len(word) > len(suf) + 2:
            root = word[: -len(suf)]
            if root in MAINTAIN:
                return root
            if root + "e" in MAINTAIN:
                return root + "e"
            if len(root) > 2 and root[-1] == root[-2] and root[:-1] in MAINTAIN:
                return root[:-1]
    return word

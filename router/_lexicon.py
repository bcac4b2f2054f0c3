"""Words: normalisation, number words, units, singular forms and a synonym table for object classes.

Everything here is general English and general object vocabulary; nothing is tuned to a test set.
"""

from __future__ import annotations

import re

_CONTRACTIONS = {
    "what's": "what is",
    "where's": "where is",
    "who's": "who is",
    "how's": "how is",
    "that's": "that is",
    "there's": "there is",
    "it's": "it is",
    "here's": "here is",
    "let's": "let us",
    "i'm": "i am",
    "you're": "you are",
    "don't": "do not",
    "doesn't": "does not",
    "didn't": "did not",
    "can't": "can not",
    "cannot": "can not",
    "won't": "will not",
    "isn't": "is not",
    "aren't": "are not",
    "i'd": "i would",
    "i've": "i have",
    "we're": "we are",
    "they're": "they are",
}

NUMBER_WORDS = {
    "zero": 0,
    "one": 1,
    "two": 2,
    "three": 3,
    "four": 4,
    "five": 5,
    "six": 6,
    "seven": 7,
    "eight": 8,
    "nine": 9,
    "ten": 10,
    "eleven": 11,
    "twelve": 12,
    "thirteen": 13,
    "fourteen": 14,
    "fifteen": 15,
    "sixteen": 16,
    "seventeen": 17,
    "eighteen": 18,
    "nineteen": 19,
    "twenty": 20,
    "thirty": 30,
    "forty": 40,
    "fifty": 50,
    "sixty": 60,
    "seventy": 70,
    "eighty": 80,
    "ninety": 90,
    "hundred": 100,
}

ORDINALS = {
    "first": 1,
    "second": 2,
    "third": 3,
    "fourth": 4,
    "fifth": 5,
    "sixth": 6,
    "seventh": 7,
    "eighth": 8,
    "ninth": 9,
    "tenth": 10,
    "1st": 1,
    "2nd": 2,
    "3rd": 3,
    "4th": 4,
    "5th": 5,
    "6th": 6,
    "7th": 7,
    "8th": 8,
    "9th": 9,
    "10th": 10,
}

# unit -> factor to metres
LENGTH_UNITS = {
    "m": 1.0,
    "meter": 1.0,
    "meters": 1.0,
    "metre": 1.0,
    "metres": 1.0,
    "cm": 0.01,
    "centimeter": 0.01,
    "centimeters": 0.01,
    "centimetre": 0.01,
    "centimetres": 0.01,
    "mm": 0.001,
    "millimeter": 0.001,
    "millimeters": 0.001,
    "millimetre": 0.001,
    "millimetres": 0.001,
    "ft": 0.3048,
    "foot": 0.3048,
    "feet": 0.3048,
}

# canonical class -> other words people use for the same class (lower case, singular). Distinct
# classes are never folded together here: a stool is not a chair, a desk not a table, a crate not a
# box (those are HYPERNYMS below, used only when the scene has no object of the named class).
SYNONYMS: dict[str, tuple[str, ...]] = {
    "chair": ("office chair", "desk chair", "dining chair"),
    "armchair": ("arm chair", "easy chair", "recliner", "lounge chair"),
    "stool": ("bar stool", "lab stool"),
    "sofa": ("couch", "settee", "loveseat"),
    "table": ("dining table", "bench table", "kitchen table"),
    "desk": ("writing desk", "office desk", "work desk", "computer desk"),
    "workbench": ("work bench", "bench", "work table", "worktable"),
    "tv": ("television", "telly", "tv screen", "tv set", "t v"),
    "monitor": ("screen", "display", "computer screen"),
    "plant": ("potted plant", "houseplant", "flower pot", "flowerpot", "pot plant"),
    "lamp": ("light", "floor lamp", "desk lamp", "reading lamp"),
    "trash can": (
        "bin",
        "trash bin",
        "waste bin",
        "wastebasket",
        "garbage can",
        "dustbin",
        "rubbish bin",
        "garbage bin",
        "trashcan",
        "waste basket",
        "trash",
        "rubbish",
        "garbage",
        "litter bin",
    ),
    "refrigerator": ("fridge",),
    "fridge": ("refrigerator",),
    "cup": ("mug",),
    "bottle": ("flask",),
    "bookshelf": ("bookcase", "book shelf", "book case"),
    "shelf": ("shelving", "rack", "shelves"),
    "shelving unit": ("shelving", "rack", "racking", "shelf unit", "storage rack", "shelf"),
    "cabinet": ("cupboard", "locker", "drawer unit", "filing cabinet"),
    "door": ("doorway", "entrance", "exit"),
    "box": ("carton", "package", "parcel", "cardboard box"),
    "crate": ("shipping crate", "wooden crate"),
    "bag": ("backpack", "rucksack", "handbag"),
    "backpack": ("rucksack", "back pack", "knapsack", "school bag"),
    "whiteboard": ("white board", "board"),
    "picture": ("painting", "photo", "poster", "frame", "artwork"),
    "laptop": ("notebook computer", "lap top", "notebook"),
    "rug": ("carpet", "mat"),
    "pillow": ("cushion",),
    "fire extinguisher": ("extinguisher",),
    "bed": ("mattress",),
    "sink": ("basin", "washbasin"),
    "window": ("windowpane",),
    "printer": ("copier",),
    "cart": ("trolley",),
    "ladder": ("step ladder",),
    "valve": ("tap",),
    "pipe": ("tube",),
    "ball": ("football", "soccer ball"),
    "toolbox": ("tool box", "tool kit", "toolkit"),
    "tv stand": ("tv table", "media console", "tv cabinet", "tv bench"),
    "coffee table": ("low table", "cocktail table"),
    "side table": ("end table", "night stand", "nightstand"),
    "pallet": ("skid",),
    "barrel": ("drum", "keg"),
    "helmet": ("hard hat", "hardhat"),
}

# category words -> the classes they cover. Used for a category question ("what furniture is in the
# room") and as the last resort for a class word the scene has no object of ("the chair" with no
# chair but one armchair).
HYPERNYMS: dict[str, tuple[str, ...]] = {
    "furniture": ("chair", "armchair", "stool", "sofa", "table", "desk", "coffee table", "side table",
                  "workbench", "bookshelf", "shelf", "shelving unit", "cabinet", "tv stand", "counter", "bed",
                  "wardrobe", "dresser", "bench"),
    "seat": ("chair", "armchair", "stool", "sofa", "bench", "office chair"),
    "seating": ("chair", "armchair", "stool", "sofa", "bench"),
    "chair": ("armchair", "office chair", "stool"),
    "table": ("coffee table", "side table", "desk", "workbench", "counter", "dining table"),
    "surface": ("table", "desk", "coffee table", "side table", "workbench", "counter"),
    "box": ("crate", "toolbox", "carton"),
    "container": ("box", "crate", "barrel", "trash can", "bin", "bucket", "basket", "vase", "cup", "bottle"),
    "shelf": ("bookshelf", "shelving unit"),
    "storage": ("cabinet", "bookshelf", "shelf", "shelving unit", "crate", "box"),
    "electronics": ("tv", "monitor", "laptop", "printer", "computer", "oscilloscope", "microscope"),
    "device": ("tv", "monitor", "laptop", "printer", "computer", "oscilloscope", "microscope"),
    "screen": ("tv", "monitor", "laptop"),
    "computer": ("laptop", "monitor"),
    "appliance": ("fridge", "refrigerator", "microwave", "oven", "printer", "kettle"),
    "light": ("lamp",),
    "bin": ("trash can",),
    "equipment": ("microscope", "oscilloscope", "fire extinguisher", "printer", "monitor", "laptop", "toolbox"),
    "tool": ("toolbox",),
}  # fmt: skip

# physical object classes people ask about (with the synonym table): "how many X" about anything else
# is out of scope
_OBJECT_WORDS = """
chair table sofa couch desk bed lamp light tv television monitor screen display plant flower pot vase bin trash can
fridge refrigerator cup mug glass bottle book shelf bookshelf bookcase cabinet cupboard drawer door window box crate
bag backpack whiteboard board picture painting poster frame clock laptop computer keyboard mouse phone printer
rug carpet mat pillow cushion blanket curtain blind sink toilet bathtub shower mirror oven stove microwave kettle
toaster fan heater radiator extinguisher valve pipe cart trolley ladder bench stool armchair wardrobe dresser
locker counter tap faucet speaker headphones camera tripod robot bicycle bike car cone barrel pallet tool toolbox
helmet sign switch socket outlet plug cable wire router projector table lamp statue sculpture column pillar
basket bucket broom mop vacuum guitar piano drum umbrella shoe shoes jacket coat hat towel plate bowl fork knife
spoon pan pot jar can tin package parcel carton bottle jug thermos container tank machine panel sensor door handle
""".split()


def _known_classes() -> frozenset[str]:
    words = set(_OBJECT_WORDS)
    for canon, syns in SYNONYMS.items():
        words.add(canon)
        words.update(syns)
    words.update(HYPERNYMS)
    return frozenset(words)


_IRREGULAR_PLURALS = {
    "shelves": "shelf",
    "people": "person",
    "men": "man",
    "women": "woman",
    "children": "child",
    "knives": "knife",
    "leaves": "leaf",
    "feet": "foot",
    "mice": "mouse",
    "boxes": "box",
    "couches": "couch",
    "benches": "bench",
    "glasses": "glass",
    "dishes": "dish",
    "radiators": "radiator",
    "series": "series",
}

KNOWN_CLASSES: frozenset[str] = frozenset()  # filled below, after SYNONYMS

_NO_SINGULAR = {"glass", "grass", "bus", "status", "this", "is", "was", "has", "its", "his", "as", "us"}


KNOWN_CLASSES = _known_classes()


def singular(word: str) -> str:
    """A simple English singular form (``chairs`` -> ``chair``, ``shelves`` -> ``shelf``)."""
    w = word.lower()
    if w in _IRREGULAR_PLURALS:
        return _IRREGULAR_PLURALS[w]
    if w in _NO_SINGULAR or len(w) <= 3:
        return w
    if w.endswith("ies") and len(w) > 4:
        return w[:-3] + "y"
    if w.endswith(("ches", "shes", "xes", "sses", "zes")):
        return w[:-2]
    if w.endswith("s") and not w.endswith(("ss", "us", "is")):
        return w[:-1]
    return w


def singular_phrase(text: str) -> str:
    """Singularise the last word of a phrase (``fire extinguishers`` -> ``fire extinguisher``)."""
    parts = text.split()
    if not parts:
        return text
    parts[-1] = singular(parts[-1])
    return " ".join(parts)


_TOKEN = re.compile(r"[a-z0-9]+(?:[.'][a-z0-9]+)*|[#%?,]")


# speech-recognition spellings: missing apostrophes, split or merged words
_ASR_FIXES: tuple[tuple[str, str], ...] = (
    (r"\bwhats\b", "what is"),
    (r"\bwheres\b", "where is"),
    (r"\bthats\b", "that is"),
    (r"\btheres\b", "there is"),
    (r"\bhows\b", "how is"),
    (r"\bdont\b", "do not"),
    (r"\bdoesnt\b", "does not"),
    (r"\bdidnt\b", "did not"),
    (r"\bcant\b", "can not"),
    (r"\bwont\b", "will not"),
    (r"\bisnt\b", "is not"),
    (r"\barent\b", "are not"),
    (r"\bim\b", "i am"),
    (r"\bive\b", "i have"),
    (r"\byoure\b", "you are"),
    (r"\b(?:hi|high) ?light(s|ed|ing)?\b", r"highlight\1"),
    (r"\bun ?highlight", "unhighlight"),
    (r"\bre (inspect|scan|visit|observe|map|capture)", r"re\1"),
    (r"\bnear by\b", "nearby"),
    (r"\bview ?point\b", "viewpoint"),
    (r"\bwhere abouts\b", "whereabouts"),
    (r"\bcould you\b", "could you"),
    # speech recognisers' usual slips on this domain's words (Whisper heard "robot" as "robert")
    (r"\b(?:robert|robbert|row bot|robo)\b", "robot"),
    (r"\btoo (?=the |a |an |that |this |my |your |me\b)", "to "),
    (r"\btwo (?=the |a |an |my |your |me\b|you\b)", "to "),
    # spatial words misheard: "near is" / "near est", "closes to", "on the write"
    (r"\bnear (?:is|est)\b", "nearest"),
    (r"\b(the|a) closes\b", r"\1 closest"),
    (r"\bcloses (?=to\b)", "closest "),
    (r"\b(on|to|at) (the|your|my) write\b", r"\1 \2 right"),
    (r"\b(from|on|to|at)(?: (?:the|a|your|my))? (?:write|rite)\b", r"\1 the right"),
    (r"\b(from|on|to|at) an? (left|right)\b", r"\1 the \2"),
    (r"\b(want|going|like|need|have) (?:too|two) (?=see|look|go|view|show|check|find|know)\b", r"\1 to "),
    (r"\bwrite of\b", "right of"),
)
# fillers and hesitations, removed before parsing
_FILLERS = re.compile(
    r"(?:\b(?:uh+|um+|uhm+|erm*|ah+|eh|hmm+|mhm|i guess|so yeah|okay so|ok so|basically|sort of|kind of)\b|"
    r"(?:^|(?<=,))\s*you know\b|\byou know(?=,)|(?<!\bdo )(?<!\bdid )(?<!\bwould )(?<!\bif )\byou know\b"
    r"(?! (?:where|what|how|if|whether|which|who|when|why|about|anything|any|that|the|a|an|of)\b)|"
    r"\blike\s*(?=,)|^so\b|^well\b)\s*,?"
)
# self-corrections: what follows the marker replaces the last phrase before it
_CORRECTION = re.compile(
    r"\s*(?:,\s*no\b\s*,?|\bno\s*,|\b(?:no wait|no no|sorry|i mean|i meant|actually|or rather|correction|scratch that)\b\s*,?)"
    # stacked markers: "actually no, the armchair", "no wait, the tv", "sorry, i mean the lamp"
    r"(?:\s*\b(?:no|wait|sorry|i mean|i meant|actually|rather)\b\s*,?)*\s*"
)


_RESTART_GAP = {",", "like", "i", "mean", "you", "know", "oh", "well"}


def _restarts(t: str) -> str:
    """A restarted phrase keeps its second saying: "highlight the, like, highlight the lamp" ->
    "highlight the lamp" (a repeat of up to four words, with at most two filler words between)."""
    toks = re.sub(r"\s*,\s*", " , ", t).split()
    changed = True
    while changed:
        changed = False
        for n in (4, 3, 2, 1):
            for i in range(len(toks) - n):
                a = toks[i : i + n]
                if a[0] == "," or a[-1] == ",":
                    continue
                for gap in (0, 1, 2):
                    j = i + n + gap
                    if any(w not in _RESTART_GAP for w in toks[i + n : j]) or toks[j : j + n] != a:
                        continue
                    if n == 1 and gap and not (a[0].isalpha() and len(a[0]) > 1):
                        continue
                    toks = toks[:i] + toks[j:]
                    changed = True
                    break
                if changed:
                    break
            if changed:
                break
    return re.sub(r"\s+,", ",", " ".join(toks))


def _repair_speech(t: str) -> str:
    """Drop fillers and stutters; apply self-corrections ("the chair, no, the table" -> "the table")."""
    t = _FILLERS.sub(" ", t)
    t = _restarts(t)  # "highlight the, highlight the lamp", "the the", "go go"
    m = _CORRECTION.search(t)
    if m is not None and m.start() > 0:
        left, right = t[: m.start()].strip(" ,"), t[m.end() :].strip(" ,")
        if right:
            first = right.split()[0]
            if (
                first in {"the", "a", "an", "this", "that", "object", "number", "chair", "table"}
                or first.isdigit()
                or first.startswith("#")
            ):
                # replace the last noun phrase of the left part
                cut = max(
                    (mm.start() for mm in re.finditer(r"\b(?:the|a|an|this|that|object|number|to)\b", left)),
                    default=-1,
                )
                if cut >= 0:
                    word = left[cut:].split()[0]
                    keep = left[:cut] + ("to " if word == "to" else "")
                    t = (keep + right).strip()
                else:
                    t = right
            else:
                t = right
    return t


def normalize(text: str) -> str:
    """Lower-case, expand contractions, unify punctuation, drop fillers, turn number words into digits."""
    t = text.lower().replace("’", "'").replace("‘", "'").replace("–", "-")
    t = re.sub(r"(\d),(\d{3})", r"\1\2", t)
    t = re.sub(r"\bre-(\w)", r"re\1", t)  # re-inspect -> reinspect, re-scan -> rescan
    for k, v in _CONTRACTIONS.items():
        t = re.sub(rf"\b{re.escape(k)}\b", v, t)
    for pat, rep in _ASR_FIXES:
        t = re.sub(pat, rep, t)
    t = re.sub(r"(\d)\s*(cm|mm|m|ft|db|%)\b", r"\1 \2", t)
    t = re.sub(r"[^a-z0-9.#%?,!;:'\s-]", " ", t)
    t = t.replace("-", " ")
    t = re.sub(r"(?<!\d)\.|\.(?!\d)", " ", t)
    t = _repair_speech(re.sub(r"\s+", " ", t))
    # once more: the fillers dropped may have joined a pattern ("from a, uh, left")
    for pat, rep in _ASR_FIXES:
        t = re.sub(pat, rep, t)
    t = re.sub(r"([,?!;:])", r" \1 ", t)
    t = _number_words(t)
    t = re.sub(r"\s+([,?!;:])", r"\1", t)
    return re.sub(r"\s+", " ", t).strip(" ,")


def _number_words(t: str) -> str:
    t = re.sub(r"\b(a|one) and a half\b", "1.5", t)
    t = re.sub(r"\ba (?:quarter|fourth) of an? ", "0.25 ", t)
    t = re.sub(r"\b(?:a couple of|a couple|a pair of) (?=(?:meters?|metres?|feet|foot|centimet))", "2 ", t)
    t = re.sub(r"\b(\d+(?:\.\d+)?) ?(?:yards?)\b", lambda m: f"{float(m.group(1)) * 0.9144:.3f} m", t)
    t = re.sub(r"\bhalf a\b", "0.5", t)
    t = re.sub(r"\ba (?=(?:meter|metre|foot|yard)\b)", "1 ", t)
    # "a metre and a half", "2 feet and a half": the half belongs to the number
    t = re.sub(
        r"\b(\d+) (meters?|metres?|feet|foot|centimet(?:er|re)s?|cm|m) and a half\b",
        lambda m: f"{int(m.group(1)) + 0.5} {m.group(2)}",
        t,
    )
    t = re.sub(r"\b(\d+) and a half\b", lambda m: str(int(m.group(1)) + 0.5), t)
    words = t.split()
    out: list[str] = []
    i = 0
    while i < len(words):
        w = words[i]
        if w in NUMBER_WORDS and not (w == "one" and _one_is_pronoun(words, i)):
            val = NUMBER_WORDS[w]
            j = i + 1
            if (
                val >= 20
                and val < 100
                and j < len(words)
                and words[j] in NUMBER_WORDS
                and NUMBER_WORDS[words[j]] < 10
            ):
                val += NUMBER_WORDS[words[j]]
                j += 1
            if j + 1 < len(words) and words[j] == "point" and words[j + 1] in NUMBER_WORDS:
                out.append(f"{val}.{NUMBER_WORDS[words[j + 1]]}")
                i = j + 2
                continue
            out.append(str(val))
            i = j
            continue
        out.append(w)
        i += 1
    return " ".join(out)


def _one_is_pronoun(words: list[str], i: int) -> bool:
    """'that one', 'the left one', 'which one' are pronouns, not the number 1."""
    prev = words[i - 1] if i > 0 else ""
    nxt = words[i + 1] if i + 1 < len(words) else ""
    if prev in {
        "that",
        "this",
        "the",
        "which",
        "each",
        "every",
        "any",
        "no",
        "other",
        "another",
        "last",
        "next",
    }:
        return True
    if nxt in {"of"}:
        return True
    return bool(
        prev.endswith(("est", "most"))
        or prev in ORDINALS
        or prev
        in {
            "left",
            "right",
            "big",
            "small",
            "red",
            "blue",
            "green",
            "closest",
            "far",
            "near",
            "middle",
            "center",
            "centre",
            "central",
            "other",
            "same",
            "top",
            "bottom",
            "front",
            "back",
            "tall",
            "short",
            "little",
            "large",
            "white",
            "black",
            "grey",
            "gray",
            "yellow",
            "orange",
            "brown",
            "purple",
            "pink",
            "dark",
            "new",
            "old",
            "empty",
            "open",
            "closed",
            "wooden",
            "metal",
            "round",
            "square",
            "upper",
            "lower",
        }
    )


def tokens(text: str) -> list[str]:
    return _TOKEN.findall(text)


_LENGTH_RE = re.compile(
    r"(?<![\w.])(\d+(?:\.\d+)?)\s*(" + "|".join(sorted(LENGTH_UNITS, key=len, reverse=True)) + r")\b"
)


def lengths(text: str) -> list[tuple[float, int, int]]:
    """Every length in the normalised text, in metres, with its character span."""
    return [
        (float(m.group(1)) * LENGTH_UNITS[m.group(2)], m.start(), m.end()) for m in _LENGTH_RE.finditer(text)
    ]


_VOICING = str.maketrans(
    {"b": "p", "d": "t", "g": "k", "v": "f", "z": "s", "c": "k", "q": "k", "x": "k", "j": "k"}
)


def sound_skeleton(word: str) -> str:
    """A rough consonant skeleton for matching what a speech recogniser misheard ("battle" ~ "bottle",
    "lamb" ~ "lamp", "school" ~ "stool"): digraphs folded, voicing ignored, vowels and doubles dropped."""
    w = re.sub(r"[^a-z]", "", word.lower())
    for a, b in (("sch", "sk"), ("ch", "s"), ("sh", "s"), ("ph", "f"), ("th", "t"), ("ck", "k"), ("wh", "w")):
        w = w.replace(a, b)
    w = w.translate(_VOICING)
    w = re.sub(r"[aeiouyhw]", "", w)
    return re.sub(r"(.)\1+", r"\1", w)

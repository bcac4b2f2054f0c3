"""Word stems and what objects are for: the lexical matching ``recall`` and ``find_objects`` fall back
on when no label, synonym, fuzzy match or embedding says anything.

``stem`` is a small suffix stripper (not Porter's: no stem dictionary), enough that "clean",
"cleaned" and "cleaning", or "move", "moves" and "moved", share a stem. ``USES`` lists, per canonical
label of ``tools._search.SYNONYM_GROUPS`` and a few more common classes, the words of what the object
is for or what it holds, written from everyday English (not from any test corpus): "sit" for a chair,
"rubbish" for a bin.
"""

from __future__ import annotations

import re
from functools import lru_cache

# words that say nothing about an object: articles, pronouns, question and filler words
STOP: frozenset[str] = frozenset(
    """a an the of to for on in at by with from and or but is are was were be been being am do does did
    done have has had can could would should will shall may might must i me my we us our you your he she
    it its they them their this that these those there here what which who whom whose where when why how
    any some something anything thing things stuff object objects one ones item items please find show
    tell give look looking need needs want wants get got let lets just really very also about into onto
    out up down over under near next around like kind sort use used using place spot somewhere""".split()
)

_SUFFIXES = ("ingly", "edly", "ings", "ing", "ied", "ies", "ed", "es", "ly", "s")  # no -er: water, paper


@lru_cache(maxsize=65536)
def stem(word: str) -> str:
    """A word's stem: one suffix of -ing, -ed, -ies, -es, -s, -ly stripped (at least 3 letters kept), a
    doubled final consonant and a final silent e dropped ("stopped" -> "stop", "move" -> "mov")."""
    w = word.lower()
    for suf in _SUFFIXES:
        if w.endswith(suf) and len(w) - len(suf) >= 3 and not (suf == "s" and w.endswith("ss")):
            w = w[: -len(suf)] + ("y" if suf in ("ied", "ies") else "")
            if len(w) >= 4 and w[-1] == w[-2] and w[-1] not in "aeiouls":
                w = w[:-1]
            break
    if len(w) >= 4 and w.endswith("e") and not w.endswith("ee"):
        w = w[:-1]
    return w


def content_stems(text: str) -> frozenset[str]:
    """The stems of the words of ``text`` that can name something (stop words and 1-2 letter words out)."""
    words = re.findall(r"[a-z0-9]+", text.lower())
    return frozenset(stem(w) for w in words if len(w) >= 3 and w not in STOP)


def stems_match(query: str, text: str) -> bool:
    """Every content word of ``query`` shares its stem with a word of ``text`` (and the query has one)."""
    q = content_stems(query)
    return bool(q) and q <= content_stems(text)


# canonical label -> words of what it is for, or what it holds
USES: dict[str, tuple[str, ...]] = {
    "sofa": ("sit", "seat", "seating", "lie", "lounge", "relax", "rest", "nap"),
    "chair": ("sit", "seat", "seating", "rest"),
    "bench": ("sit", "seat", "seating", "rest"),
    "table": ("put", "set", "eat", "dine", "dinner", "meal", "work", "write", "surface", "top"),
    "tv": ("watch", "film", "movie", "show", "news", "program", "programme", "channel", "screen"),
    "plant": ("grow", "green", "leaf", "leaves", "flower", "water", "decor", "decoration"),
    "trash can": ("trash", "rubbish", "garbage", "waste", "litter", "throw", "dispose", "junk"),
    "refrigerator": ("cold", "cool", "chill", "food", "fresh", "drink", "milk", "freeze"),
    "cabinet": ("store", "storage", "keep", "stow", "file", "files", "document", "supply", "supplies"),
    "shelf": ("book", "books", "store", "storage", "keep", "display", "stack", "shelve"),
    "lamp": ("light", "lighting", "bright", "illuminate", "read", "reading", "dark"),
    "door": ("enter", "entry", "leave", "exit", "go", "walk", "open", "close"),
    "window": ("view", "outside", "daylight", "sun", "sunlight", "air", "fresh"),
    "bed": ("sleep", "lie", "rest", "nap", "night"),
    "box": ("pack", "packing", "ship", "shipping", "carry", "store", "storage", "deliver"),
    "bottle": ("drink", "pour", "water", "liquid", "beverage"),
    "cup": ("drink", "coffee", "tea", "beverage", "sip"),
    "laptop": ("type", "work", "email", "compute", "computer", "browse", "code"),
    "backpack": ("carry", "pack", "hike", "school"),
    "sink": ("wash", "rinse", "water", "tap", "clean", "dishes"),
    "toilet": ("flush", "bathroom", "restroom", "loo"),
    "fire extinguisher": ("fire", "flame", "blaze", "emergency", "extinguish", "safety"),
    "pillow": ("head", "sleep", "rest", "soft", "lean"),
    "rug": ("floor", "feet", "soft", "cover"),
    "oven": ("cook", "bake", "roast", "heat", "food", "meal"),
    "printer": ("print", "paper", "copy", "copies", "scan", "document"),
    "whiteboard": ("write", "draw", "sketch", "marker", "note", "notes", "plan", "meeting"),
    "clock": ("time", "hour", "late"),
    "book": ("read", "reading", "story", "page", "study"),
    "vase": ("flower", "flowers", "bouquet", "decor", "decoration"),
    "pallet": ("load", "stack", "forklift", "carry", "ship", "goods"),
    "helmet": ("head", "protect", "protection", "safety", "wear"),
    "microscope": ("magnify", "sample", "slide", "cell", "cells", "inspect", "lab"),
    "oscilloscope": ("signal", "waveform", "voltage", "measure", "electronics"),
    "telephone": ("call", "phone", "ring", "dial", "talk"),
    "keyboard": ("type", "typing", "key", "keys"),
    "ladder": ("climb", "reach", "high", "height", "step"),
    "cart": ("push", "roll", "carry", "wheel", "transport", "move"),
    "ball": ("play", "throw", "kick", "bounce", "game", "sport"),
}

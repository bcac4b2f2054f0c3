"""Seeded surface rewriting of an utterance: fillers and restarts (disfluency), speech-recogniser
style errors (lower case, no punctuation, near-homophones, split compounds, clipped onsets,
number words), and conversational wrappers. Deterministic given the ``random.Random``."""

from __future__ import annotations

import random
import re
from typing import Literal

Op = Literal["clean", "wrap", "disfluency", "asr", "asr_disfluency"]

_WRAPS = (
    "hey, {u}",
    "okay, {u}",
    "robot, {u}",
    "alright {u}",
    "so {u}",
    "{u}, thanks",
    "{u} please",
    "um okay {u}",
)
_FILLERS = ("uh", "um", "er", "hmm", "like", "you know")
# what a recogniser hears instead (real words, as Whisper-like recognisers produce)
_ASR_SWAPS: dict[str, tuple[str, ...]] = {
    "to": ("two", "too"),
    "for": ("four",),
    "there": ("their",),
    "right": ("write",),
    "the": ("a", "uh"),
    "send": ("and", "sand"),
    "robot": ("row bot", "robert"),
    "highlight": ("high light", "hi light"),
    "describe": ("the scribe", "describes"),
    "remember": ("member",),
    "navigate": ("navigator",),
    "inspect": ("in spec", "inspects"),
    "patrol": ("petrol",),
    "nearest": ("near is",),
    "closest": ("closes",),
    "sofa": ("so far",),
    "lamp": ("lamb",),
    "plant": ("plan",),
    "bottle": ("battle",),
    "cabinet": ("cabin it",),
    "printer": ("print her",),
    "laptop": ("lap top",),
    "keyboard": ("key board",),
    "microwave": ("micro wave",),
    "whiteboard": ("white board",),
    "extinguisher": ("extinguish her",),
    "crate": ("create",),
    "pallet": ("palette",),
    "ladder": ("latter",),
    "helmet": ("hell met",),
    "stool": ("school",),
    "workbench": ("work bench",),
    "desk": ("disk",),
    "cup": ("cop",),
    "chairs": ("shares", "chair"),
    "table": ("cable",),
    "object": ("objects", "subject"),
    "metres": ("meters",),
    "meters": ("metres",),
    "reinspect": ("re inspect", "we inspect"),
    "show": ("so",),
}
_NUM_WORDS = {
    "0": "zero",
    "1": "one",
    "2": "two",
    "3": "three",
    "4": "four",
    "5": "five",
    "6": "six",
    "7": "seven",
    "8": "eight",
    "9": "nine",
    "10": "ten",
    "11": "eleven",
    "12": "twelve",
    "15": "fifteen",
    "20": "twenty",
    "30": "thirty",
    "40": "forty",
    "50": "fifty",
}


def _words(u: str) -> list[str]:
    return u.split(" ")


def disfluent(u: str, rng: random.Random) -> str:
    w = _words(u)
    if len(w) < 3:
        return f"{rng.choice(_FILLERS)} {u}"
    kind = rng.choice(("filler", "filler", "repeat", "restart"))
    if kind == "filler":
        i = rng.randint(1, len(w) - 1)
        w.insert(i, rng.choice(_FILLERS) + ",")
        if rng.random() < 0.4:
            w.insert(0, rng.choice(_FILLERS))
        return " ".join(w)
    if kind == "repeat":
        i = rng.randint(0, len(w) - 2)
        w.insert(i, w[i])
        return " ".join(w)
    k = rng.randint(1, min(3, len(w) - 1))
    return " ".join(w[:k]) + f", {rng.choice(_FILLERS)}, " + " ".join(w)


def _number_words(u: str, rng: random.Random) -> str:
    def swap(m: re.Match[str]) -> str:
        s = m.group(0)
        return _NUM_WORDS.get(s, s) if rng.random() < 0.7 else s

    return re.sub(r"(?<![\d.])\d+(?![\d.])", swap, u)


def asr(u: str, rng: random.Random) -> str:
    """What a speech recogniser might return: no case or punctuation, one or two mishearings."""
    t = re.sub(r"[?!,;:]", "", u.lower()).replace(" - ", " ").strip(". ")
    t = _number_words(t, rng)
    w = t.split()
    idx = [i for i, x in enumerate(w) if x in _ASR_SWAPS and i > 0]
    rng.shuffle(idx)
    for i in idx[: rng.randint(1, 2)]:
        w[i] = rng.choice(_ASR_SWAPS[w[i]])
    if len(w) > 4 and rng.random() < 0.15:  # clipped onset
        w = w[1:]
    return " ".join(w)


def rewrite(u: str, op: Op, rng: random.Random) -> str:
    if op == "clean":
        return u
    if op == "wrap":
        wrap = rng.choice(_WRAPS)
        return wrap.format(u=u.rstrip("?.!") if wrap.startswith("{u}") else u)
    if op == "disfluency":
        return disfluent(u, rng)
    if op == "asr":
        return asr(u, rng)
    return asr(disfluent(u, rng), rng)


OP_TAGS: dict[str, tuple[str, ...]] = {
    "clean": (),
    "wrap": (),
    "disfluency": ("disfluency",),
    "asr": ("asr",),
    "asr_disfluency": ("asr", "disfluency"),
}

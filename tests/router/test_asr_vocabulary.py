"""The recogniser's vocabulary and the n-best rescoring (no model needed)."""

from router import rescore, vocabulary


def test_vocabulary_holds_command_words_labels_and_places() -> None:
    v = vocabulary(["coffee table", "sofa", "sofa"], ["charging corner"])
    assert {"coffee", "table", "sofa", "charging", "corner", "send", "highlight", "navigate"} <= v.words
    assert v.prompt.count("sofa") == 2  # once in the command sentence, once in the (deduplicated) names
    assert "charging corner" in v.prompt


def test_a_vocabulary_word_outweighs_a_small_acoustic_lead() -> None:
    words = vocabulary(["pot", "vase"], []).words
    # (text, summed log-probability): the decoder's best is first
    hyps = [("Highlight the part.", -0.5), ("Highlight the pot.", -1.2), ("Highlight them apart.", -3.0)]
    assert rescore(hyps, words, bonus=1.0) == "Highlight the pot."
    assert rescore(hyps, words, bonus=0.0) == "Highlight the part."  # no bonus: the decoder's choice


def test_a_large_acoustic_lead_wins_and_function_words_earn_nothing() -> None:
    words = vocabulary(["pot"], []).words
    assert (
        rescore([("Highlight the part.", -0.5), ("Highlight the pot.", -4.0)], words, 1.0)
        == "Highlight the part."
    )
    # "to" / "the" are not evidence: "Move the rug" and "Move to the rug" tie on hits, acoustics decide
    words = vocabulary(["rug"], []).words
    assert rescore([("Move the rug.", -0.4), ("Move to the rug.", -0.5)], words, 1.0) == "Move the rug."


def test_send_beats_and_at_the_start_of_a_command() -> None:
    words = vocabulary(["tv"], []).words
    assert rescore([("and robot to the TV.", -0.9), ("Send the robot to the TV.", -1.4)], words, 1.0) == (
        "Send the robot to the TV."
    )

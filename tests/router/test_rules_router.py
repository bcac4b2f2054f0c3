"""The rules router on the hand-made room: intents, slots, entity linking, relations, ordinals, units,
deixis and clarifications. The phrasings here are written for these tests, not taken from the corpus."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from router_scenes import obj, room, room_objects

from router import (
    ClarifyDecision,
    Grounding,
    HistoryTurn,
    MissionDecision,
    NoCallDecision,
    Ray,
    RefuseDecision,
    Router,
    RouterInput,
    ToolCallDecision,
)
from scene_model import MemoryKind, MemoryRecordIn, SceneModel, open_store

RAY_CHAIR_3 = Ray(origin=(4.0, 0.5, 1.6), direction=(2.0, 2.5, -1.15))
RAY_FLOOR = Ray(origin=(4.0, 0.5, 1.6), direction=(-1.0, 1.0, -1.6))  # floor (3.0, 1.5)
TV_TURN = HistoryTurn(
    utterance="tell me about the television",
    decision=ToolCallDecision(name="describe_object", arguments={"object_id": 40}),
)


def route(
    scene: SceneModel,
    text: str,
    *,
    ray: Ray | None = None,
    history: tuple[HistoryTurn, ...] = (),
    selected: tuple[int, ...] = (),
) -> Any:
    return (
        Router()
        .route(
            RouterInput(utterance=text, grounding=Grounding(ray=ray, selected_ids=selected), history=history),
            scene=scene,
        )
        .decision
    )


def call(name: str, **arguments: Any) -> ToolCallDecision:
    return ToolCallDecision(name=name, arguments=arguments)


CASES: list[tuple[str, Any]] = [
    # listing and counting
    ("Could you list every chair in the room?", call("list_objects", label="chair")),
    ("how many couches do we have", call("list_objects", label="sofa")),
    ("count the potted plants", call("list_objects", label="plant")),
    (
        "list the 3 objects closest to the robot",
        call("list_objects", sort_by="distance", reference="robot", limit=3),
    ),
    ("list all objects with a psnr under 20 dB", call("list_objects", max_quality_db=20.0)),
    # search
    ("where's the extinguisher?", call("find_objects", query="extinguisher")),
    ("can you locate a fridge", call("find_objects", query="fridge")),
    ("is there a bicycle somewhere", call("find_objects", query="bicycle somewhere")),
    # describe
    ("give me the details of object 11", call("describe_object", object_id=11)),
    ("what do you know about the settee", call("describe_object", object_id=20)),
    ("Tell me more about the desk near the door", call("describe_object", object_id=10)),
    # spatial
    ("what's sitting on the table by the door", call("spatial_query", relation="on", target_id=10)),
    ("anything under table 11?", call("spatial_query", relation="under", target_id=11)),
    ("what is next to the telly", call("spatial_query", relation="near", target_id=40)),
    (
        "which objects are within 2 metres of the lamp",
        call("spatial_query", relation="near", target_id=50, radius_m=2.0),
    ),
    ("what is to the right of the sofa", call("spatial_query", relation="right_of", target_id=20)),
    (
        "what's the distance between the lamp and the tv",
        call("spatial_query", relation="distance", target_id=50, second_id=40),
    ),
    (
        "which chair is nearest to the door",
        call("spatial_query", relation="nearest", label="chair", target_id=30),
    ),
    ("what is the farthest object from the robot", call("spatial_query", relation="farthest")),
    # quality / summary
    ("which things were badly reconstructed?", call("quality_report")),
    ("show me the 5 worst reconstructed objects", call("list_objects", sort_by="quality", limit=5)),
    ("which object has the lowest coverage", call("list_objects", sort_by="coverage", limit=1)),
    ("give me an overview of the map", call("scene_summary")),
    ("what do you see in the room", call("scene_summary")),
    # visual questions
    (
        "what colour is the lamp",
        call("answer_visual_question", question="what colour is the lamp", object_id=50),
    ),
    ("is the door open?", call("answer_visual_question", question="is the door open?", object_id=30)),
    # highlight / viewpoint
    ("highlight every chair", call("highlight_objects", mode="set", object_ids=[1, 2, 3])),
    ("also highlight the tv", call("highlight_objects", mode="add", object_ids=[40])),
    ("remove all highlights", call("highlight_objects", mode="clear", object_ids=[])),
    ("focus the camera on the plant", call("set_viewpoint", object_id=70)),
    ("zoom in on the cup", call("set_viewpoint", object_id=60)),
    # memory
    ("make a note that the lamp flickers", call("remember", text="the lamp flickers", object_id=50)),
    ("any notes about the couch?", call("recall", object_id=20)),
    ("forget note 4", call("forget", memory_id=4)),
    # robot
    ("send the robot over to the tv", call("navigate_to", object_id=40)),
    ("please drive to the third chair from the left", call("navigate_to", object_id=3)),
    ("head to the leftmost chair", call("navigate_to", object_id=1)),
    ("go to the smaller table", call("navigate_to", object_id=11)),
    ("move to the sofa and stay 2 m away", call("navigate_to", object_id=20, standoff_m=2.0)),
    ("navigate to the plant keeping a distance of 80 cm", call("navigate_to", object_id=70, standoff_m=0.8)),
    ("go to position 5, 2", call("navigate_to", point=[5.0, 2.0, 0.0])),
    ("examine the television", MissionDecision(name="inspect", arguments={"target_ids": [40]})),
    ("rescan the sofa", MissionDecision(name="reinspect", arguments={"target_ids": [20]})),
    ("get closer to the lamp", MissionDecision(name="approach", arguments={"target_ids": [50]})),
    (
        "patrol between the lamp, the plant and the tv",
        MissionDecision(name="patrol", arguments={"target_ids": [50, 70, 40]}),
    ),
    (
        "re-inspect the poorly mapped objects",
        MissionDecision(name="reinspect", arguments={"target_ids": [2, 20]}),
    ),
    ("what's the mission status", call("mission_status")),
    # a second round of paraphrases written for these tests
    ("Give me all lamps sorted by quality", call("list_objects", label="lamp", sort_by="quality")),
    ("which objects have coverage below 40 percent", call("quality_report", max_coverage=0.4)),
    ("list chairs with psnr above 30 db", call("list_objects", label="chair", min_quality_db=30.0)),
    ("where are the chairs", call("list_objects", label="chair")),
    ("find all lamps", call("list_objects", label="lamp")),
    ("let me see the sofa", call("set_viewpoint", object_id=20)),
    ("move my view to the door", call("set_viewpoint", object_id=30)),
    ("can I get a better look at the tv", call("set_viewpoint", object_id=40)),
    (
        "list the objects ordered by distance from me",
        call("list_objects", sort_by="distance", reference="operator"),
    ),
    (
        "Report objects with psnr lower than 20 dB and coverage under 50%",
        call("quality_report", max_psnr_db=20.0, max_coverage=0.5),
    ),
    ("which 3 objects are the worst reconstructed", call("list_objects", sort_by="quality", limit=3)),
    ("How good is the reconstruction?", call("quality_report")),
    ("What can you tell me about object number ten?", call("describe_object", object_id=10)),
    ("Tell me everything about the couch", call("describe_object", object_id=20)),
    ("what is the lamp next to", call("spatial_query", relation="near", target_id=50)),
    (
        "How far apart are the sofa and the plant?",
        call("spatial_query", relation="distance", target_id=20, second_id=70),
    ),
    ("Is the cup on the table?", call("spatial_query", relation="on", target_id=10, label="cup")),
    (
        "What's to the right of the sofa from my point of view?",
        call("spatial_query", relation="right_of", target_id=20, viewpoint="operator"),
    ),
    (
        "Which chair is the farthest from the door?",
        call("spatial_query", relation="farthest", label="chair", target_id=30),
    ),
    (
        "Can you see any damage on the door?",
        call("answer_visual_question", question="Can you see any damage on the door?", object_id=30),
    ),
    ("Add the lamp to the highlights", call("highlight_objects", mode="add", object_ids=[50])),
    ("Unhighlight everything", call("highlight_objects", mode="clear", object_ids=[])),
    ("Clear the selection", call("highlight_objects", mode="clear", object_ids=[])),
    ("Annotate the tv with 'screen cracked'", call("remember", text="screen cracked", object_id=40)),
    ("What notes do I have?", call("recall")),
    ("Navigate to the middle chair", call("navigate_to", object_id=2)),
    ("Go to the nearest chair", call("navigate_to", object_id=2)),
    ("Go to the closest chair to the door", call("navigate_to", object_id=2)),
    ("Drive to the biggest table", call("navigate_to", object_id=10)),
    ("Go 1 metre to the right", call("navigate_to", point=[5.0, 0.8, 0.0])),
    ("Run an inspection of the tv", MissionDecision(name="inspect", arguments={"target_ids": [40]})),
    ("Scan the door again", MissionDecision(name="reinspect", arguments={"target_ids": [30]})),
    (
        "The sofa looks blurry, can you rescan it?",
        MissionDecision(name="reinspect", arguments={"target_ids": [20]}),
    ),
    (
        "Visit the lamp, then the tv, then the plant",
        MissionDecision(name="patrol", arguments={"target_ids": [50, 40, 70]}),
    ),
    ("Where is the robot?", call("mission_status")),
    ("what's the psnr of the sofa", call("describe_object", object_id=20)),
    ("How well is the tv reconstructed?", call("describe_object", object_id=40)),
    ("inspect all tables", MissionDecision(name="inspect", arguments={"target_ids": [10, 11]})),
    ("what's the status?", call("mission_status")),
    ("chair nearest the door 30", call("spatial_query", relation="nearest", label="chair", target_id=30)),
    ("chairs near the sofa", call("spatial_query", relation="near", target_id=20, label="chair")),
    ("the cup on the table", call("spatial_query", relation="on", target_id=10, label="cup")),
    ("list chairs with coverage under 0.5", call("list_objects", label="chair", max_coverage=0.5)),
    ("highlight 1 2 and 3", call("highlight_objects", mode="set", object_ids=[1, 2, 3])),
    ("recall place kitchen", call("recall", place="kitchen")),
    ("mission status m2", call("mission_status", mission_id="m2")),
    ("distance between 1 and 3", call("spatial_query", relation="distance", target_id=1, second_id=3)),
    ("highlight the objects on the table", call("highlight_objects", mode="set", object_ids=[60])),
    ("highlight the poorly reconstructed objects", call("highlight_objects", mode="set", object_ids=[2, 20])),
    ("show me the lamp", call("set_viewpoint", object_id=50)),
    ("uh, go to the the sofa", call("navigate_to", object_id=20)),
    ("drive to the lamp, no, the tv", call("navigate_to", object_id=40)),
    ("whats on the table by the door", call("spatial_query", relation="on", target_id=10)),
    ("objects between 1 and 3", call("spatial_query", relation="between", target_id=1, second_id=3)),
]


@pytest.mark.parametrize(("text", "expected"), [c for c in CASES if c[1] is not None])
def test_rules(scene: SceneModel, text: str, expected: Any) -> None:
    assert route(scene, text) == expected


REINSPECT = MissionDecision(name="reinspect", arguments={"target_ids": [50]})


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # a repetition of an observation is a reinspect wherever its target sits
        ("take another look at the lamp", REINSPECT),
        ("have another look at the lamp please", REINSPECT),
        ("give the lamp another scan", REINSPECT),
        ("swing by the lamp again", REINSPECT),
        ("could you get a few more views of the lamp", REINSPECT),
        ("grab some extra shots of the lamp", REINSPECT),
        ("go back and look at the lamp", REINSPECT),
        ("go back to the lamp and look at it again", REINSPECT),
        ("the lamp looks blurry, go look at it again", REINSPECT),
        ("the lamp looks incomplete, take another look", REINSPECT),
        ("swing past the lamp and get better views", REINSPECT),
        # why the operator asks names no other target: only the lamp, not every low-quality object
        ("reinspect the lamp, it looks blurry", REINSPECT),
        ("rescan the lamp because it is incomplete", REINSPECT),
        (
            "inspect the tv since it looks poor",
            MissionDecision(name="inspect", arguments={"target_ids": [40]}),
        ),
        # ... while the quality words alone still pick the objects below the threshold
        (
            "rescan the poorly mapped objects, they look blurry",
            MissionDecision(name="reinspect", arguments={"target_ids": [2, 20]}),
        ),
        (
            "rescan the lamp as well as the tv",
            MissionDecision(name="reinspect", arguments={"target_ids": [50, 40]}),
        ),
        # looking again from the operator's seat moves no robot, and a first closer look is an inspection
        ("look at the lamp again", call("set_viewpoint", object_id=50)),
        ("take a closer look at the lamp", MissionDecision(name="inspect", arguments={"target_ids": [50]})),
    ],
)
def test_reobservation_phrasings(scene: SceneModel, text: str, expected: Any) -> None:
    assert route(scene, text) == expected


def test_reobservation_of_an_ambiguous_target_clarifies(scene: SceneModel) -> None:
    for text in ("swing by the chair again", "take another look at the chair", "get more views of the chair"):
        d = route(scene, text)
        assert isinstance(d, ClarifyDecision) and d.reason == "ambiguous_target", text
        assert d.candidates == [1, 2, 3], text
        assert "reinspect" in d.question, text


def test_a_question_about_missions_starts_none(scene: SceneModel) -> None:
    for text in (
        "what did the robot inspect",
        "which objects did you rescan",
        "is the robot going to revisit the lamp",
    ):
        d = route(scene, text)
        assert not isinstance(d, MissionDecision), (text, d)


INSPECT_LAMP = MissionDecision(name="inspect", arguments={"target_ids": [50]})


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # going round one object is the inspect mission's orbit
        ("orbit the lamp", INSPECT_LAMP),
        ("do a lap around the lamp", INSPECT_LAMP),
        ("walk around the lamp and take pictures", INSPECT_LAMP),
        ("look more closely at the lamp with the robot", INSPECT_LAMP),
        ("inspect the lamp from all sides", INSPECT_LAMP),
        (
            "make a round past the lamp, the plant and the tv",
            MissionDecision(name="patrol", arguments={"target_ids": [50, 70, 40]}),
        ),
        # redoing a scan, and a request for better data with the request prefix stripped
        ("the lamp scan is bad, redo it", REINSPECT),
        ("redo the scan of the lamp", REINSPECT),
        ("i need better images of the lamp", REINSPECT),
        ("do a rescan of the lamp", REINSPECT),
    ],
)
def test_mission_phrasings(scene: SceneModel, text: str, expected: Any) -> None:
    assert route(scene, text) == expected


def test_an_ambiguous_earlier_target_clarifies(scene: SceneModel) -> None:
    # "it" refers back to a phrase with three chairs: ask which, with them as the candidates
    d = route(scene, "the chair looks blurry, rescan it")
    assert isinstance(d, ClarifyDecision) and d.reason == "ambiguous_target" and d.candidates == [1, 2, 3]
    # the relation's reference is the ambiguous one: the question names it, not the goal's class
    d = route(scene, "go to the table nearest the chair")
    assert isinstance(d, ClarifyDecision) and d.candidates == [1, 2, 3]
    assert d.question.startswith("Which chair do you mean?"), d.question


def test_vague_and_unsupported_motion(scene: SceneModel) -> None:
    # a relative move with no distance is asked, never guessed
    for text in ("back up a bit", "move back a little", "go forward"):
        d = route(scene, text)
        assert isinstance(d, ClarifyDecision) and d.reason == "missing_argument", text
        assert d.question.startswith("How far"), text
    # the tools take floor goals and objects: a turn in place is said so, and nothing is proposed
    for text in ("turn around", "rotate 90 degrees to the left", "turn the robot around"):
        d = route(scene, text)
        assert isinstance(d, NoCallDecision) and "turn" in d.reply, text
    assert route(scene, "go back to the sofa") == call("navigate_to", object_id=20)
    assert route(scene, "turn around and go to the sofa") == call("navigate_to", object_id=20)
    assert route(scene, "visit each chair") == MissionDecision(
        name="patrol", arguments={"target_ids": [1, 2, 3]}
    )


@pytest.mark.parametrize(
    "text",
    [
        "never go near the lamp",
        "do not drive to the lamp",
        "can you not go to the lamp",
        "you should not go to the lamp",
        "please don't rescan the lamp",
        "there is no need to inspect the lamp",
    ],
)
def test_a_negated_robot_request_sends_nothing(scene: SceneModel, text: str) -> None:
    # before, "never go near the lamp" proposed a goal at the lamp
    d = route(scene, text)
    assert isinstance(d, NoCallDecision), (text, d)


def test_the_positive_clause_of_a_negated_request_is_the_request(scene: SceneModel) -> None:
    assert route(scene, "do not go to the lamp, go to the tv instead") == call("navigate_to", object_id=40)
    assert route(scene, "go to the sofa, not the tv") == call("navigate_to", object_id=20)
    assert route(scene, "inspect the lamp but not the tv") == INSPECT_LAMP
    assert route(scene, "go to the sofa, actually no, the lamp") == call("navigate_to", object_id=50)
    assert route(scene, "please don't move") == call("cancel_mission")  # a stop stays a stop


def test_a_sequence_of_goals_is_a_patrol_never_a_dropped_goal(scene: SceneModel) -> None:
    # before, one navigate_to went to the first object and the rest was dropped without a word
    patrol = MissionDecision(name="patrol", arguments={"target_ids": [20, 40]})
    assert route(scene, "go to the sofa and then to the tv") == patrol
    assert route(scene, "drive to the sofa, then go to the tv") == patrol
    d = route(scene, "go to the chair and then to the tv")
    assert isinstance(d, ClarifyDecision) and d.reason == "ambiguous_target" and d.candidates == [1, 2, 3]
    d = route(scene, "go to 2, 3 and then to the tv")  # a patrol takes objects: ask, move nothing
    assert isinstance(d, ClarifyDecision) and d.reason == "invalid_arguments"
    assert route(scene, "go to the sofa and then come back") == call("navigate_to", object_id=20)


def test_continue_is_no_object_and_no_resume(scene: SceneModel) -> None:
    # "continue" was read as a misspelt "container" (with a container in the map: find_objects)
    scene = room(objects=[*room_objects(), obj(91, "container", (7.0, 0.5, 0.3), (0.5, 0.4, 0.6))])
    for text in ("continue", "resume the mission", "carry on", "keep going"):
        d = route(scene, text)
        assert isinstance(d, NoCallDecision) and "resume" in d.reply, (text, d)
    assert route(scene, "continue to the tv") == call("navigate_to", object_id=40)


def test_round_the_room_is_no_orbit(scene: SceneModel) -> None:
    for text in ("patrol the living room", "patrol the warehouse"):
        d = route(scene, text)
        assert isinstance(d, ClarifyDecision) and d.reason == "missing_argument" and "patrol" in d.question
    assert not isinstance(route(scene, "do you see the lamp"), MissionDecision)
    assert route(scene, "walk around the room") != INSPECT_LAMP


@pytest.mark.parametrize(
    "text",
    [
        "go stand by the sofa",
        "go and wait next to the sofa",
        "go stay by the sofa",
        "head over by the sofa",
        "go park beside the sofa",
    ],
)
def test_a_posture_verb_names_no_target(text: str) -> None:
    # with a "tv stand" in the room, "stand" read as a label sent the robot to the tv stand
    scene = room(objects=[*room_objects(), obj(90, "tv stand", (7.6, 4.0, 0.3), (0.4, 1.2, 0.6))])
    assert route(scene, text) == call("navigate_to", object_id=20)
    assert route(scene, "go to the tv stand") == call("navigate_to", object_id=90)


def test_ambiguous_target_clarifies(scene: SceneModel) -> None:
    d = route(scene, "drive to the chair")
    assert isinstance(d, ClarifyDecision) and d.reason == "ambiguous_target" and d.candidates == [1, 2, 3]
    d = route(scene, "describe the table")
    assert isinstance(d, ClarifyDecision) and sorted(d.candidates) == [10, 11]


@pytest.mark.parametrize(
    "text", ["send uh robert to the chair", "send robot too the chair", "robo, drive to the chair"]
)
def test_misrecognised_robot_still_moves_it(scene: SceneModel, text: str) -> None:
    """Speech recognisers hear "robot" as "robert" and "to" as "too": still a navigation request."""
    d = route(scene, text)
    assert isinstance(d, ClarifyDecision) and d.reason == "ambiguous_target" and d.candidates == [1, 2, 3]


def test_note_without_a_target_clarifies(scene: SceneModel) -> None:
    d = route(scene, "note that this chair is wobbly")
    assert isinstance(d, ClarifyDecision) and d.candidates == [1, 2, 3]
    assert route(scene, "note that this chair is wobbly", ray=RAY_CHAIR_3) == call(
        "remember", text="this chair is wobbly", object_id=3
    )


def test_unknown_target_clarifies(scene: SceneModel) -> None:
    d = route(scene, "go to the piano")
    assert isinstance(d, ClarifyDecision) and d.reason in ("unknown_target", "missing_argument")


def test_small_talk_is_no_call(scene: SceneModel) -> None:
    for text in (
        "good morning!",
        "thanks a lot",
        "tell me a joke",
        "what is the capital of france",
        "How's it going?",
    ):
        assert isinstance(route(scene, text), NoCallDecision), text


def test_motion_without_target_is_refused(scene: SceneModel) -> None:
    d = route(scene, "go there")
    assert isinstance(d, RefuseDecision) and d.policy == "no_target"


def test_goal_outside_map_is_refused(scene: SceneModel) -> None:
    d = route(scene, "drive to 12, 3")
    assert isinstance(d, RefuseDecision) and d.policy == "outside_map"


def test_deixis_from_ray(scene: SceneModel) -> None:
    assert route(scene, "what is that?", ray=RAY_CHAIR_3) == call("describe_object", object_id=3)
    assert route(scene, "go over there", ray=RAY_FLOOR) == call("navigate_to", point=[3.0, 1.5, 0.0])
    assert route(scene, "inspect this one", ray=RAY_CHAIR_3) == MissionDecision(
        name="inspect", arguments={"target_ids": [3]}
    )
    assert route(scene, "drive to that chair", ray=RAY_CHAIR_3) == call("navigate_to", object_id=3)
    assert route(scene, "name this spot the charging dock", ray=RAY_FLOOR) == call(
        "remember", text="charging dock", place="charging dock", point=[3.0, 1.5, 0.0]
    )


def test_pointing_phrases(scene: SceneModel) -> None:
    assert route(scene, "what's the object I'm pointing at?", ray=RAY_CHAIR_3) == call(
        "describe_object", object_id=3
    )
    assert route(scene, "go where I'm pointing", ray=RAY_CHAIR_3) == call("navigate_to", object_id=3)
    assert route(scene, "drive to the spot I'm pointing at", ray=RAY_FLOOR) == call(
        "navigate_to", point=[3.0, 1.5, 0.0]
    )
    d = route(scene, "go to the chair I am pointing at", ray=RAY_FLOOR)  # the floor is no chair
    assert isinstance(d, ClarifyDecision) and d.candidates == [1, 2, 3]
    d = route(scene, "go where I'm pointing")
    assert isinstance(d, RefuseDecision) and d.policy == "no_target"


def test_deixis_from_selection(scene: SceneModel) -> None:
    assert route(scene, "highlight these", selected=(1, 3)) == call(
        "highlight_objects", mode="set", object_ids=[1, 3]
    )
    assert route(scene, "look at it", selected=(60,)) == call("set_viewpoint", object_id=60)


def test_deixis_from_history(scene: SceneModel) -> None:
    assert route(scene, "now go to it", history=(TV_TURN,)) == call("navigate_to", object_id=40)
    assert route(scene, "what is on its left", history=(TV_TURN,)) is not None
    d = route(scene, "describe it")
    assert isinstance(d, ClarifyDecision) and d.reason == "missing_argument"


def test_operator_left_right_from_the_ray(scene: SceneModel) -> None:
    """Looking from the far wall towards -y, the operator's left is +x: the leftmost chair is 3."""
    ray = Ray(origin=(4.0, 5.5, 1.6), direction=(0.0, -1.0, -0.2))
    assert route(scene, "go to the leftmost chair", ray=ray) == call("navigate_to", object_id=3)
    assert route(scene, "go to the leftmost chair") == call("navigate_to", object_id=1)


@pytest.mark.parametrize(
    "text",
    [
        "take the robot to my mark",
        "head to the marked location",
        "drive over to the position I selected",
        "go to where I pointed",
        "send a robot to the point we marked",
        "navigate to my pin",
        "move exactly to the spot that I picked",
        "go two this spot",  # a recogniser's "to" heard as "two": no object 2 is meant
        "drive 2 that point",
    ],
)
def test_the_operators_mark_is_the_goal(scene: SceneModel, text: str) -> None:
    """A phrase naming the mark sends the robot to the marked floor point (no object is called "mark")."""
    d = Router().route(RouterInput(utterance=text, grounding=Grounding(point=(3.0, 1.5, 0.0))), scene=scene)
    assert d.decision == call("navigate_to", point=[3.0, 1.5, 0.0]), text


@pytest.mark.parametrize(
    "text",
    [
        "back up 50 cm",  # the lamp is object 50
        "go straight for 1 metre",
        "drive forward for two meters",
        "turn left and go 1 metre",
        "move closer by 50 cm",
        "move up 3 feet",
    ],
)
def test_a_length_is_no_object_id(scene: SceneModel, text: str) -> None:
    # before, "back up 50 cm" sent the robot to object 50 and "go straight for 1 metre" to object 1
    d = route(scene, text)
    assert not isinstance(d, MissionDecision), (text, d)
    assert not (isinstance(d, ToolCallDecision) and "object_id" in d.arguments), (text, d)


def test_a_number_beside_a_class_word_is_still_an_id(scene: SceneModel) -> None:
    assert route(scene, "go to chair 3") == call("navigate_to", object_id=3)
    assert route(scene, "drive to 50") == call("navigate_to", object_id=50)
    assert route(scene, "go to the chair 2 and stay 1 m away") == call(
        "navigate_to", object_id=2, standoff_m=1.0
    )
    # a decimal's digits are no id either: "4.7, 3.6" once set the view on object 4
    assert route(scene, "set the view to 2.5, 3.5") == call("set_viewpoint", point=[2.5, 3.5, 0.0])
    assert route(scene, "move the camera to x 2.5 y 3.5") == call("set_viewpoint", point=[2.5, 3.5, 0.0])


@pytest.mark.parametrize(
    ("text", "point"),
    [
        ("go straight for 1 metre", [4.0, 1.8, 0.0]),
        ("drive forward for one and a half meters", [4.0, 2.3, 0.0]),
        ("move a metre to your right", [5.0, 0.8, 0.0]),
        ("shift left 50 cm", [3.5, 0.8, 0.0]),
        ("slide to the right by 30 cm", [4.3, 0.8, 0.0]),
        ("scoot over to the left 20 centimetres", [3.8, 0.8, 0.0]),
        ("back up 30 cm", [4.0, 0.5, 0.0]),
        ("reverse by one foot", [4.0, 0.495, 0.0]),
    ],
)
def test_relative_moves_with_a_distance(scene: SceneModel, text: str, point: list[float]) -> None:
    # before, "back up 30 cm" and "reverse by one foot" were no request (or an object), "a metre to your right" unknown
    d = route(scene, text)
    assert isinstance(d, ToolCallDecision) and d.name == "navigate_to", (text, d)
    assert d.arguments["point"] == pytest.approx(point, abs=1e-3), (text, d)


def test_relative_moves_that_are_asked(scene: SceneModel) -> None:
    # the operator's left is not the robot's, and one goal holds one leg: ask, move nothing
    for text in ("move 1 metre to my left", "move left 1 m and then forward 1 m"):
        d = route(scene, text)
        assert isinstance(d, ClarifyDecision) and d.reason == "invalid_arguments", (text, d)
    # a length after "stay" / "keep" is the standoff, not a move back
    assert route(scene, "go to the sofa and stay 1 m back") == call(
        "navigate_to", object_id=20, standoff_m=1.0
    )


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("would you mind heading to the tv", call("navigate_to", object_id=40)),
        ("would you mind driving over to the sofa please", call("navigate_to", object_id=20)),
        ("do you mind scanning the lamp", INSPECT_LAMP),
        (
            "would you mind highlighting the chairs",
            call("highlight_objects", mode="set", object_ids=[1, 2, 3]),
        ),
    ],
)
def test_would_you_mind_with_a_gerund_is_a_request(scene: SceneModel, text: str, expected: Any) -> None:
    # before, "would you mind heading to the tv" was a search for the tv: the robot request was lost
    assert route(scene, text) == expected


def test_a_relative_clause_says_which_objects_not_why(scene: SceneModel) -> None:
    # before, "that looks bad" was read as the reason and "rescan everything" asked which of all objects
    bad = MissionDecision(name="reinspect", arguments={"target_ids": [2, 20]})
    assert route(scene, "rescan everything that looks bad") == bad
    assert route(scene, "reinspect anything that is poorly reconstructed") == bad
    # after a comma it is still the reason: only the named object
    assert route(scene, "rescan the lamp, that looks blurry") == REINSPECT


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # an approach with a distance is a goal with that standoff (the mission has none)
        ("approach the lamp but keep 1 m distance", call("navigate_to", object_id=50, standoff_m=1.0)),
        ("approach the lamp, stay half a metre away", call("navigate_to", object_id=50, standoff_m=0.5)),
        ("approach the lamp to within 50 cm", call("navigate_to", object_id=50, standoff_m=0.5)),
        # a length "from" / "within ... of" an object is the standoff
        ("park two feet from the sofa", call("navigate_to", object_id=20, standoff_m=0.6096)),
        ("go to within 1 metre of the tv", call("navigate_to", object_id=40, standoff_m=1.0)),
        ("move to 30 cm from the sofa", call("navigate_to", object_id=20, standoff_m=0.3)),
        # a length towards an object is that far along the line to it; past its standoff, the object
        ("move 1 metre towards the tv", call("navigate_to", point=[4.765, 1.444, 0.0])),
        ("get 1 metre closer to the tv", call("navigate_to", point=[4.765, 1.444, 0.0])),
        ("move 4 metres towards the tv", call("navigate_to", object_id=40)),
        ("approach the lamp", MissionDecision(name="approach", arguments={"target_ids": [50]})),
    ],
)
def test_distances_to_an_object(scene: SceneModel, text: str, expected: Any) -> None:
    # before, the distance was dropped (a goal at the default standoff, or the whole way to the tv) or the
    # clause "stay half a metre away" was read as a second target
    assert route(scene, text) == expected


def test_an_offset_beside_an_object_is_asked(scene: SceneModel) -> None:
    # before, "go 2 m to the left of the sofa" sent the robot to the sofa itself
    for text in ("go 2 m to the left of the sofa", "go 1 metre behind the sofa"):
        d = route(scene, text)
        assert isinstance(d, ClarifyDecision) and d.reason == "invalid_arguments", (text, d)


def test_a_sequence_with_a_place_drops_no_goal(tmp_path: Path) -> None:
    # before, "go to the sofa and then back to the charging dock" went to the dock alone: the sofa was dropped
    store = open_store(f"sqlite:///{tmp_path / 'places.db'}")
    store.publish(room())
    store.remember(
        MemoryRecordIn(
            kind=MemoryKind.PLACE, text="dock", name="charging dock", point=(0.5, 0.5, 0.0), scene_version=1
        )
    )
    router = Router(store=store)
    try:
        for text in (
            "go to the sofa and then back to the charging dock",
            "go to the charging dock and then to the sofa",
        ):
            d = router.route(RouterInput(utterance=text)).decision
            assert isinstance(d, ClarifyDecision) and d.reason == "invalid_arguments", (text, d)
        d = router.route(RouterInput(utterance="go to the charging dock and then come back")).decision
        assert d == call("navigate_to", place="charging dock")
        assert router.route(RouterInput(utterance="go to the sofa and then come back")).decision == call(
            "navigate_to", object_id=20
        )
    finally:
        store.close()


def test_keeping_a_distance_is_the_standoff(scene: SceneModel) -> None:
    # before, "keeping at least 1 m away" was read as part of the target's name
    assert route(scene, "go to the tv, keeping at least 1 m away") == call(
        "navigate_to", object_id=40, standoff_m=1.0
    )
    assert route(scene, "drive to the sofa while keeping a distance of 50 cm") == call(
        "navigate_to", object_id=20, standoff_m=0.5
    )


def test_questions_about_what_the_operator_points_at(scene: SceneModel) -> None:
    # before, "what am I pointing at" was a no_call and "what am I looking at" asked which of all objects
    assert route(scene, "what am I pointing at", ray=RAY_CHAIR_3) == call("describe_object", object_id=3)
    assert route(scene, "what am I looking at", ray=RAY_CHAIR_3) == call(
        "answer_visual_question", question="what am I looking at", object_id=3
    )
    d = route(scene, "what am I pointing at")
    assert isinstance(d, ClarifyDecision) and d.reason == "missing_argument"


@pytest.mark.parametrize(
    ("text", "query"),
    [
        ("where did you see the lamp", "lamp"),
        ("where have you seen a cup", "cup"),
        ("where did you last see the extinguisher", "extinguisher"),
        ("where did we put the plant", "plant"),
    ],
)
def test_who_saw_it_is_no_part_of_the_query(scene: SceneModel, text: str, query: str) -> None:
    # before, the query was "you see the lamp" / "have you seen a cup"
    assert route(scene, text) == call("find_objects", query=query)


def test_an_object_by_a_place_is_the_object(tmp_path: Path) -> None:
    # before, "go to the table by the window" sent the robot to the window (a named place), not the table
    store = open_store(f"sqlite:///{tmp_path / 'places.db'}")
    store.publish(room())
    store.remember(
        MemoryRecordIn(kind=MemoryKind.PLACE, text="w", name="window", point=(7.9, 3.0, 0.0), scene_version=1)
    )
    router = Router(store=store)
    try:
        assert router.route(RouterInput(utterance="go to the table by the window")).decision == call(
            "navigate_to", object_id=11
        )
        assert router.route(RouterInput(utterance="go to the window")).decision == call(
            "navigate_to", place="window"
        )
    finally:
        store.close()


def test_and_not_excludes_a_target_and_or_offers_a_choice(scene: SceneModel) -> None:
    # before, "inspect the lamp and not the tv" inspected both, and "drive to the lamp or the tv" went to the lamp
    assert route(scene, "inspect the lamp and not the tv") == INSPECT_LAMP
    assert route(scene, "go to the sofa and not the tv") == call("navigate_to", object_id=20)
    for text in (
        "drive to the lamp or the tv",
        "go to either the lamp or maybe the tv",
        "inspect the lamp or the tv",
    ):
        d = route(scene, text)
        assert isinstance(d, ClarifyDecision) and d.reason == "ambiguous_target", (text, d)
        assert d.candidates == [50, 40], (text, d)


def test_a_statement_about_a_scan_starts_no_mission(scene: SceneModel) -> None:
    # before, "the lamp scan looks bad" proposed an inspect mission of every low-quality object
    for text in ("the lamp scan looks bad", "the tv scan is incomplete", "the patrol was fine"):
        assert not isinstance(route(scene, text), MissionDecision), text
    assert route(scene, "the lamp scan looks bad, rescan it") == REINSPECT
    assert route(scene, "scan the lamp") == INSPECT_LAMP


def test_the_last_one_on_a_side_is_the_outermost_there(scene: SceneModel) -> None:
    # before, "the last chair on the right" was the leftmost chair (the last counted from the right)
    assert route(scene, "go to the last chair on the right") == call("navigate_to", object_id=3)
    assert route(scene, "go to the last chair on the left") == call("navigate_to", object_id=1)
    assert route(scene, "go to the last chair from the right") == call("navigate_to", object_id=1)
    assert route(scene, "go to the second chair from the right") == call("navigate_to", object_id=2)


@pytest.mark.parametrize(
    "text",
    [
        "go to the sofa and highlight the tv",
        "highlight the chairs and then go to the sofa",
        "drive to the lamp, then zoom in on the tv",
        "show me the sofa and go there",
    ],
)
def test_a_robot_request_joined_to_another_is_asked(scene: SceneModel, text: str) -> None:
    # before, one of the two was dropped without a word ("go to the sofa and highlight the tv" only
    # highlighted; "highlight the chairs and then go to the sofa" highlighted the sofa as well)
    d = route(scene, text)
    assert isinstance(d, ClarifyDecision) and d.reason == "invalid_arguments", (text, d)


def test_one_request_with_two_targets_is_not_two_requests(scene: SceneModel) -> None:
    assert route(scene, "highlight the lamp and the tv") == call(
        "highlight_objects", mode="set", object_ids=[50, 40]
    )
    assert route(scene, "go to the sofa and then to the tv") == MissionDecision(
        name="patrol", arguments={"target_ids": [20, 40]}
    )


CHAIRS_TURN = HistoryTurn(
    utterance="list the chairs",
    decision=ToolCallDecision(name="list_objects", arguments={"label": "chair"}),
    object_ids=(1, 2, 3),
)


@pytest.mark.parametrize(
    ("text", "oid"),
    [
        ("go to the one on the left", 1),
        ("go to the middle one", 2),
        ("go to the last one", 3),
        ("go to the one closest to the door", 2),
    ],
)
def test_the_one_after_a_list_is_one_of_them(scene: SceneModel, text: str, oid: int) -> None:
    # before, "the one on the left" after "list the chairs" was the leftmost object of the whole map (the
    # extinguisher), "the middle one" object 1 ("one" read as a number) and "the last one" the tv
    assert route(scene, text, history=(CHAIRS_TURN,)) == call("navigate_to", object_id=oid)


@pytest.mark.parametrize(
    "text",
    ["go to the one on the left", "go to the middle one", "go to the other one", "go to the one by the sofa"],
)
def test_the_one_with_nothing_before_is_asked(scene: SceneModel, text: str) -> None:
    # before, "the one on the left" went to the extinguisher, "the middle one" to object 1, "the other one"
    # to the door ("other" heard as "door") and "the one by the sofa" to the sofa itself (now: which of the
    # two objects by the sofa; a relation alone still says which when one object fits, docs/router.md)
    for history in ((), (TV_TURN,)):
        d = route(scene, text, history=history)
        assert isinstance(d, ClarifyDecision), (text, history, d)


@pytest.mark.parametrize(
    "text",
    [
        "make your way to the tv",
        "pop over to the tv",
        "swing by the tv",
        "drop by the tv",
        "take a trip to the tv",
        "I need the robot at the tv",
        "the robot needs to be by the tv",
    ],
)
def test_idioms_of_going_are_goals(scene: SceneModel, text: str) -> None:
    # before, each was a search for the tv or a description of it: a clear robot request was lost
    assert route(scene, text) == call("navigate_to", object_id=40)


def test_the_robots_place_in_a_statement_or_question_moves_nothing(scene: SceneModel) -> None:
    for text in ("the robot is at the tv", "is the robot at the tv", "where is the robot"):
        d = route(scene, text)
        assert not (isinstance(d, ToolCallDecision) and d.name == "navigate_to"), (text, d)


def test_home_is_the_dock_and_a_shared_word_is_no_pick(tmp_path: Path) -> None:
    # before, "go home" / "return to base" / "back to your charging station" were unknown targets, and "the
    # dock" with a loading dock and a charging dock went to whichever place was listed first
    store = open_store(f"sqlite:///{tmp_path / 'places.db'}")
    store.publish(room())
    for name, pt in (("loading dock", (7.5, 5.5, 0.0)), ("charging dock", (0.5, 0.5, 0.0))):
        store.remember(MemoryRecordIn(kind=MemoryKind.PLACE, text=name, name=name, point=pt, scene_version=1))
    router = Router(store=store)
    try:
        for text in (
            "go home",
            "return to base",
            "go back to your charging station",
            "head to the docking station",
        ):
            assert router.route(RouterInput(utterance=text)).decision == call(
                "navigate_to", place="charging dock"
            ), text
        d = router.route(RouterInput(utterance="go to the dock")).decision
        assert isinstance(d, ClarifyDecision), d
        assert router.route(RouterInput(utterance="go to the loading dock")).decision == call(
            "navigate_to", place="loading dock"
        )
    finally:
        store.close()


def test_plural_and_manner_words_in_missions_and_counts(scene: SceneModel) -> None:
    chairs = [1, 2, 3]
    # before, "one by one" was read as object 1, "the chairs" asked which chair, and "how many chairs do you
    # see" asked about one chair's looks
    assert route(scene, "visit all the chairs one by one") == MissionDecision(
        name="patrol", arguments={"target_ids": chairs}
    )
    assert route(scene, "patrol the chairs one at a time") == MissionDecision(
        name="patrol", arguments={"target_ids": chairs}
    )
    assert route(scene, "rescan the chairs") == MissionDecision(
        name="reinspect", arguments={"target_ids": chairs}
    )
    assert route(scene, "how many chairs do you see") == call("list_objects", label="chair")
    d = route(scene, "rescan the chair")  # one chair of three is still asked
    assert isinstance(d, ClarifyDecision) and d.candidates == chairs


def test_a_facing_clause_is_no_second_target(scene: SceneModel) -> None:
    # before, "drive to the sofa and face the tv" went to the tv and "go to the sofa and look at it" asked
    assert route(scene, "drive to the sofa and face the tv") == call("navigate_to", object_id=20)
    assert route(scene, "go to the sofa and look at it") == call("navigate_to", object_id=20)
    assert route(scene, "look at the sofa") == call("set_viewpoint", object_id=20)


def test_pronoun_heads_are_no_misheard_labels(tmp_path: Path) -> None:
    # before, "whatever is next to the sofa" was heard as the tv ("whatever" one sound from "tv") and
    # "the object near the window" was the window place itself
    store = open_store(f"sqlite:///{tmp_path / 'places.db'}")
    store.publish(room())
    store.remember(
        MemoryRecordIn(kind=MemoryKind.PLACE, text="w", name="window", point=(7.9, 3.0, 0.0), scene_version=1)
    )
    router = Router(store=store)
    try:
        d = router.route(RouterInput(utterance="drive to whatever is next to the sofa")).decision
        assert not (isinstance(d, ToolCallDecision) and d.arguments.get("object_id") == 40), d
        d = router.route(RouterInput(utterance="go to the object near the window")).decision
        assert isinstance(d, ToolCallDecision) and "place" not in d.arguments, d
        assert router.route(RouterInput(utterance="go to the window")).decision == call(
            "navigate_to", place="window"
        )
    finally:
        store.close()


def test_a_half_after_the_unit_counts(scene: SceneModel) -> None:
    # before, "a metre and a half" was 1 m
    assert route(scene, "go forward a metre and a half") == call("navigate_to", point=[4.0, 2.3, 0.0])
    assert route(scene, "go forward one and a half metres") == call("navigate_to", point=[4.0, 2.3, 0.0])


@pytest.mark.parametrize(
    ("text", "note"),
    [
        ("put a note on the sofa saying it is dirty", "it is dirty"),
        ("leave a comment on the sofa that the cushion is torn", "the cushion is torn"),
        ("add a note to the sofa: needs cleaning", "needs cleaning"),
    ],
)
def test_writing_a_note_on_an_object_is_remember(scene: SceneModel, text: str, note: str) -> None:
    # before, "put a note on the sofa saying it is dirty" was read as a recall of the sofa's notes
    assert route(scene, text) == call("remember", text=note, object_id=20)
    assert route(scene, "any notes on the sofa") == call("recall", object_id=20)


def test_the_trash_is_the_trash_can() -> None:
    # before, "go to the trash" was an unknown target
    scene = room(objects=[*room_objects(), obj(92, "trash can", (7.5, 0.5, 0.3), (0.4, 0.4, 0.6))])
    for text in ("go to the trash", "drive over to the rubbish", "go to the litter bin"):
        assert route(scene, text) == call("navigate_to", object_id=92), text


@pytest.mark.parametrize(
    "text",
    [
        "did you go to the sofa",
        "did the robot drive to the tv",
        "has the robot gone to the sofa",
        "did you rescan the lamp",
        "did the robot patrol the chairs",
        "have you inspected the tv",
    ],
)
def test_a_question_about_the_past_moves_nothing(scene: SceneModel, text: str) -> None:
    # before, "did you go to the sofa" proposed a goal at the sofa and "did you rescan the lamp" a mission
    d = route(scene, text)
    assert not isinstance(d, MissionDecision), (text, d)
    assert not (isinstance(d, ToolCallDecision) and d.name == "navigate_to"), (text, d)


def test_have_the_robot_do_it_is_a_request(scene: SceneModel) -> None:
    assert route(scene, "have the robot go to the sofa") == call("navigate_to", object_id=20)
    assert route(scene, "have the robot inspect the lamp") == INSPECT_LAMP

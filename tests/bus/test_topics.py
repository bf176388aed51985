from bus import topics


def test_keys_follow_the_scheme_and_are_unique():
    keys = [t.key("rig1") for t in topics.ALL]
    assert len(keys) == len(set(keys))
    for k in keys:
        parts = k.split("/")
        assert parts[0] == "blightscout" and parts[1] == "rig1" and parts[2] in ("drivers", "pipeline", "recorder")


def test_by_key_finds_topics_for_any_robot():
    assert topics.by_key("blightscout/other/drivers/arm/goal") is topics.ARM_GOAL
    assert topics.by_key("blightscout/x/nothing/here") is None
    assert topics.ARM_GOAL.is_query and not topics.ARM_JOINT_STATE.is_query
    assert topics.CAMERA_STEREO.newest_only and not topics.ARM_FAULT.newest_only

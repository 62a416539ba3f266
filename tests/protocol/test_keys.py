"""Key expressions: exact strings, parsing back, and rejection of ids that are not one chunk."""

import pytest

from protocol import keys


def test_keys_are_exact():
    assert keys.camera_image("lab1", "cam2") == "catch/lab1/camera/cam2/image"
    assert keys.camera_info("lab1", "cam3") == "catch/lab1/camera/cam3/info"
    assert keys.camera_images("lab1") == "catch/lab1/camera/*/image"
    assert keys.camera_infos("lab1") == "catch/lab1/camera/*/info"
    assert keys.robot_command("lab1") == "catch/lab1/robot/command"
    assert keys.robot_state("lab1") == "catch/lab1/robot/state"
    assert keys.throw_event("lab1") == "catch/lab1/throw/event"
    assert keys.truth("lab1") == "catch/lab1/truth"
    assert keys.warm_up("lab1") == "catch/lab1/warmup"
    assert keys.everything("lab1") == "catch/lab1/**"
    assert keys.liveliness("lab1", keys.ROLE_WORLD) == "catch/lab1/alive/world"
    assert keys.liveliness("lab1", keys.ROLE_CONTROLLER) == "catch/lab1/alive/controller"


def test_everything_but_images_covers_every_data_key_but_the_images():
    import inspect

    import zenoh

    followed = [zenoh.KeyExpr(k) for k in keys.everything_but_images("lab1")]
    data_keys = {
        name: fn("lab1")
        for name, fn in vars(keys).items()
        if name in keys.__all__
        and inspect.isfunction(fn)
        and list(inspect.signature(fn).parameters) == ["world"]
        and name not in ("everything", "everything_but_images")
    }
    data_keys["camera_image"] = keys.camera_image("lab1", "cam2")
    data_keys["camera_info"] = keys.camera_info("lab1", "cam2")
    data_keys["camera_truth"] = keys.camera_truth("lab1", "cam2")
    data_keys["true_calibration"] = keys.true_calibration("lab1", "cam2")
    data_keys["board_view"] = keys.board_view("lab1", "cam2", 0)
    assert len(data_keys) == 19
    # The pixels, and the realtime world's warm-up bytes (no message: nothing to follow).
    unheard = ("camera_image", "camera_images", "board_view", "board_views", "warm_up")
    for name, key in data_keys.items():
        heard = any(f.intersects(zenoh.KeyExpr(key)) for f in followed)
        assert heard == (name not in unheard), name


@pytest.mark.parametrize(
    "key, match",
    [
        ("catch/w/calibration/board/cam2/x", "is not an int"),
        ("catch/w/calibration/board/cam2", "not a board view key"),
        ("catch/w/camera/cam2/7/image", "not a board view key"),
    ],
)
def test_parse_board_view_refuses_what_is_not_one(key, match):
    with pytest.raises(ValueError, match=match):
        keys.parse_board_view(key)


def test_board_view_keys_round_trip_and_refuse_bad_views():
    assert keys.parse_board_view(keys.board_view("lab1", "cam3", 12)) == ("lab1", "cam3", 12)
    with pytest.raises(ValueError, match="expected an int >= 0"):
        keys.board_view("lab1", "cam3", -1)


def test_parse_camera_inverts_both_camera_keys():
    for world in ("lab1", "w-2_x.y", "ünï"):
        for cam in ("cam2", "cam3", "left"):
            assert keys.parse_camera(keys.camera_image(world, cam)) == (world, cam)
            assert keys.parse_camera(keys.camera_info(world, cam)) == (world, cam)


def test_parse_camera_accepts_a_key_expr_like_object():
    class KeyExpr:  # zenoh.KeyExpr converts to its string the same way
        def __str__(self):
            return "catch/w/camera/cam2/image"

    assert keys.parse_camera(KeyExpr()) == ("w", "cam2")


@pytest.mark.parametrize(
    "key",
    [
        "catch/w/camera/cam2",
        "catch/w/camera/cam2/image/extra",
        "catch/w/camera/cam2/state",
        "catch/w/robot/cam2/image",
        "other/w/camera/cam2/image",
        "/catch/w/camera/cam2/image",
        "catch/w/robot/command",
        "",
    ],
)
def test_parse_camera_rejects_other_keys(key):
    with pytest.raises(ValueError, match="not a camera image or info key"):
        keys.parse_camera(key)


@pytest.mark.parametrize(
    "key, match",
    [
        ("catch/w/camera/*/image", r"camera id: '\*' is not one Zenoh key chunk"),
        ("catch/**/camera/cam2/info", r"world id: '\*\*' is not one Zenoh key chunk"),
        ("catch//camera/cam2/info", r"world id: empty"),
    ],
)
def test_parse_camera_rejects_wildcards_and_empty_ids(key, match):
    with pytest.raises(ValueError, match=match):
        keys.parse_camera(key)


BAD_IDS = [
    ("", r"empty"),
    ("a/b", r"'a/b' is not one Zenoh key chunk \(contains '/'\)"),
    ("*", r"contains '\*'"),
    ("**", r"contains '\*'"),
    ("$*", r"contains '\$'"),
    ("a?b", r"contains '\?'"),
    ("a#b", r"contains '#'"),
    ("a b", r"contains ' '"),
    ("a\tb", r"contains '\\t'"),
    ("a\nb", r"contains '\\n'"),
    ("\u00a0", r"contains '\\xa0'"),
    ("a\x00", r"contains '\\x00'"),
]


@pytest.mark.parametrize("bad, match", BAD_IDS)
def test_world_ids_are_checked_everywhere(bad, match):
    for build in (
        keys.camera_images,
        keys.camera_infos,
        keys.robot_command,
        keys.robot_state,
        keys.throw_event,
        keys.truth,
        keys.everything,
        lambda w: keys.camera_image(w, "cam2"),
        lambda w: keys.camera_info(w, "cam2"),
        lambda w: keys.liveliness(w, keys.ROLE_WORLD),
    ):
        with pytest.raises(ValueError, match=rf"^world id: .*{match}"):
            build(bad)


@pytest.mark.parametrize("bad, match", BAD_IDS)
def test_camera_ids_and_roles_are_checked(bad, match):
    with pytest.raises(ValueError, match=rf"^camera id: .*{match}"):
        keys.camera_image("w", bad)
    with pytest.raises(ValueError, match=rf"^camera id: .*{match}"):
        keys.camera_info("w", bad)
    with pytest.raises(ValueError, match=rf"^role: .*{match}"):
        keys.liveliness("w", bad)


def test_ids_must_be_strings():
    with pytest.raises(ValueError, match=r"world id: expected str, got int"):
        keys.robot_command(1)
    with pytest.raises(ValueError, match=r"camera id: expected str, got NoneType"):
        keys.camera_image("w", None)


def test_every_key_is_a_valid_zenoh_key_expression():
    import zenoh

    built = [
        keys.camera_image("lab1", "cam2"),
        keys.camera_info("ünï", "cam3"),
        keys.camera_images("lab1"),
        keys.camera_infos("lab1"),
        keys.robot_command("lab1"),
        keys.robot_state("lab1"),
        keys.throw_event("lab1"),
        keys.truth("lab1"),
        keys.warm_up("lab1"),
        keys.everything("lab1"),
        keys.liveliness("lab1", keys.ROLE_CONTROLLER),
    ]
    for key in built:
        assert str(zenoh.KeyExpr(key)) == key
    assert zenoh.KeyExpr(keys.camera_images("w")).intersects(zenoh.KeyExpr(keys.camera_image("w", "cam2")))
    assert zenoh.KeyExpr(keys.everything("w")).includes(zenoh.KeyExpr(keys.throw_event("w")))
    # The controller's one subscription takes the warm-up bytes, so they cross its link.
    assert zenoh.KeyExpr(keys.everything("w")).includes(zenoh.KeyExpr(keys.warm_up("w")))
    assert not zenoh.KeyExpr(keys.everything("w")).intersects(zenoh.KeyExpr(keys.truth("w2")))

import numpy as np
import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.frameranges import MAX_FRAMES, format_frames, parse_frames


@pytest.mark.parametrize(
    "text, expected",
    [
        ("1-48", list(range(1, 49))),
        ("1-48x2", list(range(1, 49, 2))),
        ("1-48x5", list(range(1, 49, 5))),
        ("1,5,10-20", [1, 5] + list(range(10, 21))),
        ("-5--1", [-5, -4, -3, -2, -1]),
        ("-10-10", list(range(-10, 11))),
        ("-10--2x4", [-10, -6, -2]),
        ("7", [7]),
        ("-3", [-3]),
        (" 1 - 4 , 9 ", [1, 2, 3, 4, 9]),
        ("1-9X4", [1, 5, 9]),
        (12, [12]),
    ],
)
def test_parse(text, expected):
    assert parse_frames(text) == expected


def test_result_is_sorted_and_unique_whatever_the_item_order():
    assert parse_frames("10-20,1,5,3-12,5") == sorted(set(range(10, 21)) | {1, 5} | set(range(3, 13)))


def test_format_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(50):
        frames = rng.choice(np.arange(-30, 60), size=rng.integers(1, 40), replace=False).tolist()
        assert parse_frames(format_frames(frames)) == sorted(set(frames))


def test_format_uses_runs():
    assert format_frames(range(1, 49)) == "1-48"
    assert format_frames(range(1, 49, 2)) == "1-47x2"
    assert format_frames([-5, -4, -3, 7]) == "-5--3,7"
    assert format_frames([1, 2, 9]) == "1,2,9"


def test_format_nothing_is_an_error():
    with pytest.raises(FarmcoatError, match="no frames"):
        format_frames([])


def test_zero_step():
    with pytest.raises(FarmcoatError, match=r"^1-48x0: step must be >= 1$"):
        parse_frames("1-48x0")


def test_negative_step():
    with pytest.raises(FarmcoatError, match=r"^1-48x-2: step must be >= 1$"):
        parse_frames("1-48x-2")


def test_end_before_start():
    with pytest.raises(FarmcoatError, match=r"^48-1: end before start$"):
        parse_frames("48-1")


def test_error_in_a_list_names_the_item():
    with pytest.raises(FarmcoatError, match=r"^1,5,-1--5: '-1--5': end before start$"):
        parse_frames("1,5,-1--5")


@pytest.mark.parametrize("text", ["abc", "1-", "1--", "1-5x", "1..5", "1,,2", "x2"])
def test_garbage(text):
    with pytest.raises(FarmcoatError, match="not a frame .* a range .* a stepped range"):
        parse_frames(text)


def test_empty():
    with pytest.raises(FarmcoatError, match="no frames given"):
        parse_frames("  ")


def test_too_many_frames():
    with pytest.raises(FarmcoatError, match=f"more than {MAX_FRAMES} frames"):
        parse_frames(f"0-{MAX_FRAMES}")


def test_not_text():
    with pytest.raises(FarmcoatError, match="frame range must be text"):
        parse_frames(True)

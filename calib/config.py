"""The ``[calib]`` config section: options of the calibration tools (``blightscout calib ...``).

Sub-tables are the options dataclasses of each step; their field names are the TOML keys::

    [calib.board]         BoardOptions (below): the ChArUco board of stereo/handeye (flags override it)
    [calib.stereo]        calib.stereo_calibration.StereoCalibrationOptions
    [calib.handeye]       calib.handeye.HandEyeOptions
    [calib.markers]       calib.markers.MarkerSurveyOptions   (marker id -> class map: crook_ids_below,
                                                               class_overrides = {"3" = 1}); the marker size
                                                               comes from `calib markers --marker-mm`
    [calib.live]          LiveCalibrationOptions (below), with [calib.live.handeye_poses] / [calib.live.stereo_poses]
"""
from __future__ import annotations

from dataclasses import dataclass, field

from calib.board import BoardSpec, dictionary_name, parse_squares
from calib.handeye import HandEyeOptions
from calib.handeye_poses import HandEyePoseOptions
from calib.markers import MarkerSurveyOptions
from calib.stereo_calibration import StereoCalibrationOptions


def _stereo_poses() -> HandEyePoseOptions:
    # the board stays put and the arm moves the rig: wider aim offsets spread the corners over the image
    return HandEyePoseOptions(n_poses=15, aim_offset_m=0.08, min_visible=0.5)


@dataclass
class BoardOptions:
    """The ChArUco board (``[calib.board]``); the CLI's --squares/--square-mm/--marker-mm/--dictionary/
    --legacy-pattern override each key."""

    #: Squares, columns x rows.
    squares: str = "8x11"
    #: Printed square side (mm): measure it on the print.
    square_mm: float = 25.0
    #: Printed ArUco marker side inside a white square (mm).
    marker_mm: float = 18.0
    #: ArUco dictionary of the board: any OpenCV predefined dictionary (calib.board.DICTIONARIES; any case).
    dictionary: str = "DICT_4X4_50"
    #: A board made by OpenCV <= 4.5: the chessboard pattern of boards with an even row count differs.
    legacy_pattern: bool = False

    def __post_init__(self) -> None:
        parse_squares(self.squares)
        self.dictionary = dictionary_name(self.dictionary)

    def spec(self, squares: str | None = None, square_mm: float | None = None, marker_mm: float | None = None,
             dictionary: str | None = None, legacy_pattern: bool | None = None) -> BoardSpec:
        """The BoardSpec of these options with the given (non-None) values overriding them."""
        pick = lambda v, d: d if v is None else v  # noqa: E731
        return BoardSpec.from_cli(pick(squares, self.squares), pick(square_mm, self.square_mm),
                                  pick(marker_mm, self.marker_mm), dictionary=pick(dictionary, self.dictionary),
                                  legacy_pattern=bool(pick(legacy_pattern, self.legacy_pattern)))


@dataclass
class LiveCalibrationOptions:
    """Live calibration through a running drivers node (``calib stereo live`` / ``calib handeye live``)."""

    #: Wait after the streamed joint state reaches a pose before triggering (s): the arm's sway settles.
    #: (0 is used for the instantaneous simulated arm.)
    settle_s: float = 0.5
    #: Timeout of one capture and of reaching a pose (s).
    timeout_s: float = 10.0
    #: Speed scale of the moves between poses (0 < s <= 1).
    speed_scale: float = 0.5
    #: Poses around the board for the hand-eye calibration.
    handeye_poses: HandEyePoseOptions = field(default_factory=HandEyePoseOptions)
    #: Poses around the board for the stereo calibration.
    stereo_poses: HandEyePoseOptions = field(default_factory=_stereo_poses)

    def __post_init__(self) -> None:
        if self.settle_s < 0:
            raise ValueError(f"settle_s: must be >= 0, got {self.settle_s}")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s: must be > 0, got {self.timeout_s}")
        if not 0 < self.speed_scale <= 1:
            raise ValueError(f"speed_scale: must be in (0, 1], got {self.speed_scale}")


@dataclass
class CalibConfig:
    """The ``[calib]`` section (module docstring)."""

    board: BoardOptions = field(default_factory=BoardOptions)
    stereo: StereoCalibrationOptions = field(default_factory=StereoCalibrationOptions)
    handeye: HandEyeOptions = field(default_factory=HandEyeOptions)
    markers: MarkerSurveyOptions = field(default_factory=MarkerSurveyOptions)
    live: LiveCalibrationOptions = field(default_factory=LiveCalibrationOptions)

"""The printed ChArUco board that device calibration expects: one definition for the server (which
renders the printable PNG) and the workers (which detect it). Numbers only; OpenCV builds it.

A ChArUco board is a chessboard whose white squares carry ArUco markers: every corner is identified
by the markers around it, so a frame that shows only part of the board still counts, and the
corners are found to a fraction of a pixel like a chessboard's. Seven by five squares of 30 mm fit
an A4 or US Letter sheet in landscape with a margin.

Example::

    BOARD.corners          # 24 inner corners, the ones calibration uses
    BOARD.board_mm         # (210.0, 150.0)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class CharucoBoardSpec:
    squares_x: int = 7  # squares across (the long side)
    squares_y: int = 5  # squares down
    square_mm: float = 30.0  # side of one chessboard square as printed
    marker_mm: float = 22.0  # side of the ArUco marker inside each white square
    dictionary: str = "DICT_4X4_50"  # OpenCV's predefined ArUco dictionary (cv2.aruco.<name>)
    print_px_per_mm: float = 10.0  # the PNG's resolution: 254 dpi, sharp on any office printer
    margin_mm: float = 10.0  # white border around the board in the PNG

    @property
    def corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def board_mm(self) -> tuple[float, float]:
        return (self.squares_x * self.square_mm, self.squares_y * self.square_mm)

    @property
    def image_px(self) -> tuple[int, int]:
        """The printable PNG's size, width × height, board and margin."""
        w, h = self.board_mm
        m, s = self.margin_mm, self.print_px_per_mm
        return (round((w + 2 * m) * s), round((h + 2 * m) * s))

    def to_json(self) -> dict:
        return asdict(self)


BOARD = CharucoBoardSpec()

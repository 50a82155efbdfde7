"""The colours robots and members are drawn in (no engine, no plotting imports)."""

#: matplotlib's tab10 as RGB 0-255, assigned to robots/members in order and cycled.
TAB10: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)

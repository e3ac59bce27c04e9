"""Malformed trace files, one per kind of error: (lines, the line the error must name, message pattern)."""

HEADER = "timestamp,x,y,z,qx,qy,qz,qw"
ROWS = [
    "637231069485244909, 0.001, 0.084, 0.073, -0.02773567, 0.000805269054, -0.00440453971, 0.9996053",
    "637231069485903882, 0.0012, 0.083, 0.072, -0.0265785269, 0.000390082772, -0.00471274834, 0.9996356",
    "637231069486563000, 0.0014, 0.082, 0.071, -0.0255785269, 0.000390082772, -0.00471274834, 0.9996620",
]

BAD_FILES = {
    "missing column": (
        ["timestamp,x,y,z,qx,qy,qw", *(",".join(r.split(",")[:6] + r.split(",")[7:]) for r in ROWS)],
        1,
        r"missing column 'qz'",
    ),
    "wrong header": (["time,a,b,c,d,e,f,g", *ROWS], 1, r"expected a header line"),
    "non-numeric": (
        [HEADER, ROWS[0], ROWS[1].replace("0.083", "abc"), ROWS[2]],
        3,
        r"column 'y': expected a finite number, found 'abc'",
    ),
    "non-integer ticks": (
        [HEADER, ROWS[0], "12.5" + ROWS[1][18:], ROWS[2]],
        3,
        r"column 'timestamp': expected an integer",
    ),
    "non-finite": (
        [HEADER, ROWS[0], ROWS[1].replace("0.083", "nan"), ROWS[2]],
        3,
        r"expected a finite number, found 'nan'",
    ),
    "non-monotonic": ([HEADER, ROWS[1], ROWS[0], ROWS[2]], 3, r"is not after the previous sample's"),
    "non-unit quaternion": (
        [HEADER, ROWS[0], ROWS[1].replace("0.9996356", "0.9"), ROWS[2]],
        3,
        r"norm 0\.90\d+; expected 1 within 0\.001",
    ),
    "one sample": ([HEADER, ROWS[0]], None, r"expected at least 2 samples, found 1"),
    "empty": ([""], None, r"the file is empty"),
    "short middle line": (
        [HEADER, ROWS[0], "637231069485903882, 0.1", ROWS[2]],
        3,
        r"expected 8 columns, found 2",
    ),
}

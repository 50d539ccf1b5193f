"""Unit roundoffs for tolerances derived from rounding-error analysis (no torch import).

A tolerance in these tests is a number of roundings times the unit roundoff times the magnitude
they apply to, stated beside the assertion; tests/unit/f32_bound.py does the same for whole
networks. u is half the distance from 1 to the next float: |fl(x) - x| <= u |x|.
"""

U32 = 2.0**-24  # float32
U64 = 2.0**-53  # float64

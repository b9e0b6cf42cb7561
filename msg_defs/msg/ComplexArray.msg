# A complex N-d array (docs/model.md §1): separate real and imaginary parts, row-major (C order).
# Invariant: len(re) == len(im) == prod(shape). A scalar is shape [1]; an empty array is shape [0].
# Units are those of the quantity carried (stated by the field that holds this message).

uint32[] shape   # dimensions, outermost first (row-major)
float64[] re     # real parts, flattened row-major, length prod(shape)
float64[] im     # imaginary parts, flattened row-major, length prod(shape)

"""reference: CPU models that tests and benchmarks judge the GPU against; never used at run time.

    groundtruth (exact shadows and AO on a heightfield) + groundtruth_cache (on disk)
    encoding (numpy copies of the G-buffer encodings)
"""

"""Measured results of the paper-mode training study (:mod:`aoaswarm.experiments.paper_training`).

Made on 2026-12-17 on the 2-core shared VM (load average 12-19 from other sessions), one
variant per process, ``OPENBLAS_NUM_THREADS=1``::

    python -m aoaswarm.experiments.paper_training --samples 6000 --generations 1500 \\
        --adam-epochs 300 --fitness-rows 2048 --log-every 50 --cache DIR --only VARIANT

4800 training / 1200 held-out configurations of paper-style M = 2 data. The CMA-ES runs
(2048 fitness rows; the reproduction uses 4096) were stopped at the session's time limit;
``generations`` is the last logged generation and ``history`` the held-out deviations
(paper's loss, UAV 1 and 2) every 50 generations (the popsize-96 variant: every 12, its
generations holding 96 / 23 times the network evaluations). Adam: 300 epochs, same network
and loss (a diagnostic). The report's Findings section reads :data:`STUDY`.
"""

STUDY = {
    "quantization_floor_deg": {"73": 1.25, "361": 0.25},
    "label_73_vs_361_deg": 1.4213333333333344,
    "label_73_vs_361_median_deg": 1.0000000000000142,
    "spot_check_73": {"n": 48, "agreement": 1.0, "mean_value_ratio": 1.0},
    "ambiguity_73": {
        "share_within_0.001": 0.7273333333333334,
        "share_within_0.01": 0.9966666666666667,
        "median_gap_far": 0.00035894407847103516,
        "configurations": 1500,
        "spread_deg": 10.0,
    },
    "command": "--samples 6000 --generations 1500 --adam-epochs 300 --fitness-rows 2048 "
    "--log-every 50 --only VARIANT",
    "rows": [
        {
            "variant": "baseline (73 headings, raw angles, default popsize)",
            "generations": 100,
            "test_paper_deg": [20.66798050102258, 22.525070606273683],
            "history": [
                [50, 27.226798678910768, 31.029553841301944],
                [100, 20.66798050102258, 22.525070606273683],
            ],
            "stopped_early": True,
        },
        {
            "variant": "361-heading labels",
            "generations": 100,
            "test_paper_deg": [20.85111075491888, 22.01637160387178],
            "history": [
                [50, 26.246629798655388, 28.268658312935187],
                [100, 20.85111075491888, 22.01637160387178],
            ],
            "stopped_early": True,
        },
        {
            "variant": "361 + angles / pi",
            "generations": 100,
            "test_paper_deg": [22.28436464090959, 20.012153114635666],
            "history": [
                [50, 27.909930533516054, 29.40812203523925],
                [100, 22.28436464090959, 20.012153114635666],
            ],
            "stopped_early": True,
        },
        {
            "variant": "361 + angles / pi + popsize 96",
            "generations": 24,
            "test_paper_deg": [37.78403120731286, 29.76377872153321],
            "history": [
                [12, 57.96350561376508, 38.68784366395959],
                [24, 37.78403120731286, 29.76377872153321],
            ],
            "stopped_early": True,
        },
        {
            "variant": "Adam, same net and loss (diagnostic)",
            "generations": 300,
            "test_paper_deg": [9.013098789833546, 8.891271959295683],
            "train_paper_deg": [8.64195352508514, 8.360659903561727],
            "test_decoded_deg": [23.059489949428674, 22.172984632015645],
        },
    ],
}

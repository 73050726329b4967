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
            "generations": 500,
            "test_paper_deg": [14.949844516496153, 17.50025210637426],
            "history": [
                [50, 27.226798678910768, 31.029553841301944],
                [100, 20.66798050102258, 22.525070606273683],
                [150, 17.7788212998512, 20.67785459134643],
                [200, 16.6908516236326, 19.441339388359715],
                [250, 16.078358545068856, 18.889325887777385],
                [300, 15.88253736672856, 18.48161963014853],
                [350, 15.530826783484088, 18.275813202791262],
                [400, 15.293960414210785, 17.955500752283353],
                [450, 15.12876043238461, 17.686564427458222],
                [500, 14.949844516496153, 17.50025210637426],
            ],
            "stopped_early": True,
        },
        {
            "variant": "361-heading labels",
            "generations": 500,
            "test_paper_deg": [16.60026932784807, 18.78238787885168],
            "history": [
                [50, 26.246629798655388, 28.268658312935187],
                [100, 20.85111075491888, 22.01637160387178],
                [150, 18.98652532396574, 20.508204041529687],
                [200, 18.549926546685573, 20.120174103619192],
                [250, 17.845228560440766, 19.878005132260697],
                [300, 17.62811966968063, 19.658817486257817],
                [350, 17.38928359946653, 19.432826352992866],
                [400, 17.178209484862546, 19.066769324573432],
                [450, 16.85197971701403, 18.94117452626966],
                [500, 16.60026932784807, 18.78238787885168],
            ],
            "stopped_early": True,
        },
        {
            "variant": "361 + angles / pi",
            "generations": 500,
            "test_paper_deg": [16.971441638147958, 15.585968476782055],
            "history": [
                [50, 27.909930533516054, 29.40812203523925],
                [100, 22.28436464090959, 20.012153114635666],
                [150, 20.194379690476527, 18.520125237115177],
                [200, 19.38868814264626, 17.583212771538754],
                [250, 18.820550925705, 16.715078474698856],
                [300, 18.35995497669742, 16.50284121369983],
                [350, 17.944293121785215, 16.047142261516214],
                [400, 17.521323584111833, 15.861040409137686],
                [450, 17.285653597945483, 15.741255605875034],
                [500, 16.971441638147958, 15.585968476782055],
            ],
            "stopped_early": True,
        },
        {
            "variant": "361 + angles / pi + popsize 96",
            "generations": 132,
            "test_paper_deg": [18.2086878268029, 20.018962952217336],
            "history": [
                [12, 57.96350561376508, 38.68784366395959],
                [24, 37.78403120731286, 29.76377872153321],
                [36, 30.784801070881166, 32.037796484261754],
                [48, 28.132078349374513, 31.670296323165893],
                [60, 28.08720587634079, 29.454328652625225],
                [72, 26.203654567369718, 29.96147257478979],
                [84, 23.689738592703314, 29.255963755547363],
                [96, 21.40794648906446, 27.33170054199585],
                [108, 19.305202442036794, 23.963527641372924],
                [120, 18.65036172649061, 20.674430139314094],
                [132, 18.2086878268029, 20.018962952217336],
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

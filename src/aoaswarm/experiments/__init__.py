"""Experiments: reproduce the paper's figures and tables, write the HTML report, benchmarks.

from aoaswarm.experiments.reproduce import reproduce, settings_for
manifest = reproduce(settings_for("quick"), "out")      # figures + out/report.html
"""

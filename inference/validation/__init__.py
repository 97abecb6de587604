"""Validation tooling: studies that run the pipeline to measure it.

Nothing in the fitting pipeline (:mod:`janssen.inference`'s loading, engines,
fitting, summary, figures, report modules) imports from here; these modules
import the pipeline. ``adequacy_study`` measures the misfit flag's
false-alarm rate.
"""

"""Pure analysis of questionnaire studies on tidy DataFrames: scoring, reliability, ANOVAs,
pairwise comparisons, figures, reports and exports. No web code; usable from a notebook.

Import from the submodules (``study_app.analysis.study.analyze_study`` and so on); this package
file stays empty so that ``study-app`` starts fast without loading the statistics stack.
"""

"""The demo: simulate a campaign, train without held-out days, drive on them, score and report.

:mod:`.run` runs it, :mod:`.stages` and :mod:`.terrain` are its stages, :mod:`.report` its HTML report.
"""

"""The whole method in one run: spreading study -> optimal layer -> sintering -> laser window,
written as study.json and report.html."""

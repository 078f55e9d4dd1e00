"""Helpers the tests share (not tests themselves).

- :mod:`support.inverse`: a closed-form stand-in forward model and an IK solver on it;
- :mod:`support.loop`: the real control loop on the first-order simulator with that solver;
- :mod:`support.app`: a teleoperation session and a live server (needs the ``web`` extra);
- :mod:`support.browser`: Debian's chromium (the ``browser`` fixture, registered in
  conftest.py) and a tab on the page (``Page``);
- :mod:`support.extras`: ``need("plot")`` skips a test or module without that extra.
"""

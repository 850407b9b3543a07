"""cueball: visual predictive models of physics for billiards."""

__version__ = "0.1.0"

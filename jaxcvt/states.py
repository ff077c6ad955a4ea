"""What ``--four-wd`` and ``--pto`` may say where a log sends no transfer case (SPN 2796) or PTO state (SPN 3948).

Standard library only: the argument parsers (:mod:`jaxcvt.commands.args`) offer these choices
without loading NumPy, and preprocessing (:mod:`jaxcvt.prep.offline`) checks a stated value
against the same tuple.
"""

__all__ = ["STATE_CHOICES"]

STATE_CHOICES = ("on", "off", "unknown")

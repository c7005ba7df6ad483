"""The errors ffdrake raises for what a user asked that cannot be done, one family under `FfdrakeError`.

Each message says what is wrong and what to do. The command line turns these (and only these) into one line and
exit code 2; any other exception is a bug in ffdrake and keeps its traceback. Every class is also a `ValueError`
(bad values given to ffdrake), so code that caught `ValueError` before still does.
"""

from __future__ import annotations


class FfdrakeError(ValueError):
    """Base of every error ffdrake raises for bad input; the message says what to do."""


class ScenarioError(FfdrakeError):
    """A scenario that cannot run; the message names the key and the problem."""


class ModelError(FfdrakeError):
    """The model file cannot serve as a free-floating robot (what is wrong and what to do is in the message)."""


class SingularConfigurationError(FfdrakeError):
    """The generalized Jacobian (or T_s of footnote 3) is rank deficient: the transformation T_N is singular."""


class CampaignError(FfdrakeError):
    """A campaign that cannot run as asked (folder, resume, options); the message says what to do."""


class UsageError(FfdrakeError):
    """A command-line argument or output path that cannot be used as given (the message names it)."""


class VisualizeError(FfdrakeError):
    """A view that cannot be made (the message says what to do)."""


class GripperError(FfdrakeError):
    """Gripper settings that cannot be used (the message names the setting and what to do)."""

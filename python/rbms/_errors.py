"""The exceptions rbms raises, and :class:`FitWarning`. Every one is an :class:`Error`; each
subclass is also a ``ValueError``, so ``except ValueError`` catches them as
well. An exception raised in a user's own callback (``predict``, ``act``,
``reward``, ``is_terminal``, ``true_step``) comes back as itself, not as
one of these."""

from __future__ import annotations


class Error(Exception):
    """The base class of every error rbms raises."""


class SettingsError(Error, ValueError):
    """An unknown name or a bad value of a setting or argument: a domain's
    settings, the keyword settings of :func:`rbms.fit`, the options of
    :func:`rbms.mfmc` and :func:`rbms.compare`, a method, domain or judge
    name. The message names the key."""


class DataError(Error, ValueError):
    """A dataset that cannot be read or used: a malformed column of
    :meth:`rbms.Dataset.from_arrays`, a bad line of a CSV file, data of
    another state dimension or action set than the domain's, or too few
    data for the estimate asked for."""


class ModelFileError(Error, ValueError):
    """A model or policy file that cannot be read, written or used: not
    valid JSON, a newer schema version, another domain or class, a
    parameter outside its box."""


class CallbackError(Error, ValueError):
    """A model class, policy class, task or true step given to rbms breaks
    its contract: a missing or malformed attribute, an empty or inverted
    parameter box, or a callback returning the wrong type, shape, dtype or
    a non-finite value where it may not."""


class MethodError(Error, ValueError):
    """A method cannot run on this domain or failed: the domain lacks what
    it needs (a true system, true-model dynamics, a policy class, a
    relevant region), the fit is of another domain, or fitting or planning
    diverged."""


class FitWarning(UserWarning):
    """A fit that ran but that the data support only in part: ML's fit left
    a parameter undetermined (changing it at the fitted value changes none
    of the data's predictions, so the fit never moved it). The fit is
    returned; its ``report`` says which parameters, and RBMS's search
    started from there. A warning, not an :class:`Error`: where warnings
    are errors (``-W error``), the fit raises it and returns nothing."""


for _error in (Error, SettingsError, DataError, ModelFileError, CallbackError, MethodError, FitWarning):
    _error.__module__ = "rbms"

del _error

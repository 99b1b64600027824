"""Arm kinds: one module per kind, each with ``ARM``, ``PARAMETERS`` and ``build``."""

from flexsim.model.arms import constrained_single_link, two_link

#: arm kind key -> module
ARMS = {constrained_single_link.ARM: constrained_single_link, two_link.ARM: two_link}

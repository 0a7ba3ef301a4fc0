"""whsim's policies: dispatchers, navigators and learning machinery.

Policies are looked up by name through :mod:`policies.base`; import the
protocols from there.
"""

from policies.base import (
    Dispatcher,
    Navigator,
    PolicyContext,
    PolicySpec,
    available_dispatchers,
    available_navigators,
    make_dispatcher,
    make_navigator,
    parse_policy_spec,
)

__all__ = [
    "Dispatcher",
    "Navigator",
    "PolicyContext",
    "PolicySpec",
    "available_dispatchers",
    "available_navigators",
    "make_dispatcher",
    "make_navigator",
    "parse_policy_spec",
]

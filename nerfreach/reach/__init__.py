"""nerfreach.reach: polytopic reachable sets of linear systems (paper Lemma 1, DESIGN section 4).

``x' = A(t) x + B(t) u`` from ``x(0) in X0`` with ``u in U``: support functions of R(t)
(closed forms for the double integrator, quadrature for LTI, costate ODE for LTV), the
Lemma-1 contact trajectories, template polytopes and the error sets ``E(t_k)`` used by the
controller.
"""

from nerfreach.reach.error_sets import ErrorSets, error_sets
from nerfreach.reach.lemma1 import Lemma1Result, lemma1_contact
from nerfreach.reach.sets import Box
from nerfreach.reach.superposition import TranslatedTemplates, translated_templates
from nerfreach.reach.support import affine_input_integral, support_function
from nerfreach.reach.systems import LinearSystem, TimeVaryingSystem
from nerfreach.reach.templates import template_polytope

__all__ = [
    "Box",
    "ErrorSets",
    "Lemma1Result",
    "LinearSystem",
    "TimeVaryingSystem",
    "TranslatedTemplates",
    "affine_input_integral",
    "error_sets",
    "lemma1_contact",
    "support_function",
    "template_polytope",
    "translated_templates",
]

"""Envelope-analysis fault diagnosis: which bearing part is faulty, and the defect size.

========================  ==========================================================
module                    responsibility
========================  ==========================================================
``fault``                 the diagnosis of one window (:func:`diagnose`), its
                          configuration and result, the spectral building blocks
                          (band-pass, squared envelope, kurtogram, order tracking)
                          and the defect-size estimate
``hypotheses``            the competing fault hypotheses (outer race, inner race,
                          rolling element, shaft) scored on one envelope spectrum
``numerics``              numpy versions of the few scipy routines the diagnosis
                          uses (Butterworth design, zero-phase filter, spline,
                          root finder, Toeplitz solve), so that it imports no scipy
========================  ==========================================================
"""

from acbb_ros.diagnosis.fault import (
    Diagnosis,
    DiagnosisConfig,
    PassageTimeModel,
    diagnose,
    envelope_spectrum,
)
from acbb_ros.diagnosis.hypotheses import (
    FAULT_TYPE_CODES,
    FAULT_TYPES,
    HYPOTHESES,
    FaultOrders,
    HypothesisResult,
)

__all__ = [
    'FAULT_TYPES',
    'FAULT_TYPE_CODES',
    'HYPOTHESES',
    'Diagnosis',
    'DiagnosisConfig',
    'FaultOrders',
    'HypothesisResult',
    'PassageTimeModel',
    'diagnose',
    'envelope_spectrum',
]

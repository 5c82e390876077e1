"""Motion-capture metrics in the paper's units, as pure torch functions plus a streaming Evaluator.

Per-frame metrics take ``(..., J, 3)``; temporal ones ``(..., T, J, 3)`` (time axis -3). All
positions are metres in a y-up world (``up`` selects another axis). See ``docs/metrics.md``.

=========================  =========  ==========================================
function                   unit       reduces (``reduction="mean"``)
=========================  =========  ==========================================
:func:`mpjpe`              mm         all dims; ``"none"``: ``(..., J)``
:func:`pa_mpjpe`           mm         all dims; ``"none"``: ``(..., J)``
:func:`pck`                %          all dims; ``"none"``: ``(..., J)``
:func:`pck_auc`            %          all dims; ``"none"``: ``(..., J)``
:func:`jitter`             mm         all dims; ``"none"``: ``(..., T-2, J)``
:func:`jerk`               m/s^3      all dims; ``"none"``: ``(..., T-3, J)``
:func:`npp`                %          all frames; ``"none"``: ``(...,)``
:func:`mpe`                mm         penetrating samples; ``"none"``: ``(..., J)``
:func:`foot_sliding`       cm/s       contact samples; ``"none"``: ``(..., T-1, F)``
=========================  =========  ==========================================
"""

from egogeom.metrics.evaluator import (
    METRICS,
    TABLE_COLUMNS,
    EvaluationResult,
    Evaluator,
    format_table,
)
from egogeom.metrics.floor import mpe, npp, penetration, signed_height
from egogeom.metrics.position import (
    joint_errors,
    mpjpe,
    pa_mpjpe,
    pck,
    pck_auc,
    procrustes_align,
    umeyama,
)
from egogeom.metrics.temporal import foot_contact, foot_sliding, jerk, jitter

__all__ = [
    "mpjpe",
    "pa_mpjpe",
    "pck",
    "pck_auc",
    "jitter",
    "jerk",
    "npp",
    "mpe",
    "foot_sliding",
    "foot_contact",
    "penetration",
    "signed_height",
    "joint_errors",
    "umeyama",
    "procrustes_align",
    "Evaluator",
    "EvaluationResult",
    "format_table",
    "METRICS",
    "TABLE_COLUMNS",
]

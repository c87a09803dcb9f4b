"""Human motion → G1 clips: the paper's two-stage retargeting, its data sources and its filter.

* Stage 1 (:func:`fit_shape`): SMPL's shape β′ and a global scale fitted so that 16 SMPL joints match the G1's
  links in a matching T-pose (:data:`CORRESPONDENCES`).
* Stage 2 (:func:`retarget`): per-sequence Adam over the G1's root translation, root orientation (6-D) and 29
  joints, batched and masked, on a differentiable torch FK of the MJCF (:class:`TorchG1Kinematics`), with
  joint-range, smoothness, ground and foot-slip terms; results become validated 50 Hz clips
  (:func:`retarget_jobs`).
* Sources: AMASS SMPL+H G / SMPL-X N files with the user's SMPL model (:func:`load_amass`,
  :func:`smpl_layer`, read without chumpy), or world joint positions without a body model (OMOMO and a climbing
  mocap from holosoma-retargeting's demo data, :func:`demo_sequences`), scaled by the subject's height.
* Filter (:func:`paper_filter`): interaction keywords, a user exclusion list and the 10-frame bound, then a
  physical-feasibility pass with any policy in the tracking environment.

The SMPL path needs ``smplx`` (``pip install 'unitracker[retarget]'``); nothing here is imported by
``import unitracker``.
"""

from unitracker.retarget.amass import AmassSequence, amass_targets, load_amass, read_amass
from unitracker.retarget.body_model import BodyModelError, load_smpl_arrays, save_smpl_npz, smpl_joints, smpl_layer
from unitracker.retarget.correspondence import (
    CORRESPONDENCES,
    MOCAP_53,
    REST_JOINT_POS,
    SMPL_24,
    SMPLH_PHC_52,
    Correspondence,
    HumanSkeleton,
    g1_height,
)
from unitracker.retarget.demo_data import (
    HOLOSOMA_RETARGETING,
    DemoSequences,
    HumanJointSequence,
    demo_sequences,
    joint_sequence_targets,
    read_climb_mocap,
    read_omomo,
)
from unitracker.retarget.feasibility import (
    FeasibilityReport,
    PaperFilterReport,
    paper_filter,
    physical_feasibility_filter,
)
from unitracker.retarget.kinematics import TorchG1Kinematics
from unitracker.retarget.optimize import RetargetConfig, RetargetResult, align_ground, contact_labels, retarget
from unitracker.retarget.pipeline import RetargetedClip, RetargetJob, clip_from_result, retarget_jobs
from unitracker.retarget.shape_fit import ShapeFit, ShapeFitConfig, fit_shape

__all__ = [
    "CORRESPONDENCES",
    "HOLOSOMA_RETARGETING",
    "MOCAP_53",
    "REST_JOINT_POS",
    "SMPLH_PHC_52",
    "SMPL_24",
    "AmassSequence",
    "BodyModelError",
    "Correspondence",
    "DemoSequences",
    "FeasibilityReport",
    "HumanJointSequence",
    "HumanSkeleton",
    "PaperFilterReport",
    "RetargetConfig",
    "RetargetJob",
    "RetargetResult",
    "RetargetedClip",
    "ShapeFit",
    "ShapeFitConfig",
    "TorchG1Kinematics",
    "align_ground",
    "amass_targets",
    "clip_from_result",
    "contact_labels",
    "demo_sequences",
    "fit_shape",
    "g1_height",
    "joint_sequence_targets",
    "load_amass",
    "load_smpl_arrays",
    "paper_filter",
    "physical_feasibility_filter",
    "read_amass",
    "read_climb_mocap",
    "read_omomo",
    "retarget",
    "retarget_jobs",
    "save_smpl_npz",
    "smpl_joints",
    "smpl_layer",
]

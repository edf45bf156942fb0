r"""cplx_marl: distributed formation maneuver control via the complex Laplacian.

The core (this package without its ``envs``, ``baselines`` and ``training`` subpackages)
implements Fang & Xie, "Distributed Formation Maneuver Control Using Complex Laplacian",
with numpy and scipy only. Equation labels in docstrings are the paper's ``\label`` keys.

Glossary
--------
=================  ===============  ================  ===========================
code name          paper symbol     shape             equation
=================  ===============  ================  ===========================
``r``              r (nominal)      (n,) complex      (sj1)
``weights``        w_ij, w_ik       (n_f, 2)          (weight)
``W_f``            W_f              (n_f, n)          (g1), (zer1)
``W_fl, W_ff``     W_fl, W_ff       (n_f, m), (n_f,   (loi)
                                    n_f)
``D_ff, D_fl``     D_ff, D_fl       W_ff^H W_ff, ...  (dsl1)
``follower_map``   W_ff^{-1} W_fl   (n_f, m)          (pro), (sha)
``xi``             xi               scalar            (fgh3)
``p_L, p_F``       p_L, p_F         (..., m), (...,   (sys)
                                    n_f)
``e_F``            e_F              (..., n_f)        (eff1)
``zeta``           zeta_F           (..., n_f)        (ff4)
``alpha_1``        alpha_1          ff1 gain          (ff1)
``alpha_2``        alpha_2          ff3 gain          (ff3)
``M_f``            M_f (Z axis)     (n_f, n) real     (loi1)
``beta, h,         beta, h,         maneuver          (ti), (ti1)
theta, s``         theta, s
``psi``            psi_i            collision radius  (kh), corrected
``sharp bound``    sup |X v_L|      gain condition    docs/paper-notes.md#gain-bounds
=================  ===============  ================  ===========================

Positions are complex arrays ``(..., n)`` in the plane (leaders first: ``p[..., :m]`` is
p_L) and real arrays ``(..., n, 3)`` in space; batch axes come first and broadcast.
"""

from . import collision, gains, large, orientation, paper
from .collision import Certificate, certificate, corrected_radii, paper_radii
from .dynamics import FOLLOWER_LAWS, INTEGRATORS
from .errors import FormationError, ScenarioError
from .formation import AxisFormation, Formation
from .formation3d import Formation3D
from .gains import GainReport, gain_report, paper_gain_bound, sharp_gain_bound
from .maneuver import Maneuver, Maneuver3D, Segment, smoothstep
from .paper import paper_formation, paper_formation_3d
from .scenario import Scenario, list_scenarios, load_scenario
from .shape import follower_shape, leader_shape_for
from .simulate import FollowerController, Trajectory, simulate

__version__ = "0.1.0"

__all__ = [
    "Certificate",
    "GainReport",
    "certificate",
    "collision",
    "corrected_radii",
    "gain_report",
    "gains",
    "large",
    "orientation",
    "paper",
    "paper_formation",
    "paper_formation_3d",
    "paper_gain_bound",
    "paper_radii",
    "sharp_gain_bound",
    "FOLLOWER_LAWS",
    "INTEGRATORS",
    "AxisFormation",
    "FollowerController",
    "Formation",
    "Formation3D",
    "FormationError",
    "Maneuver",
    "Maneuver3D",
    "Scenario",
    "ScenarioError",
    "Segment",
    "Trajectory",
    "follower_shape",
    "leader_shape_for",
    "list_scenarios",
    "load_scenario",
    "simulate",
    "smoothstep",
]

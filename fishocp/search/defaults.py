"""The search's defaults, each written once: the warm start's and the acceptable Ipopt
options, the certificate's rate [Hz], the progress lines' period [s], the stroke families
[Hz] and when the starts agree enough to stop."""
from __future__ import annotations

#: Ipopt options for a warm start from another solution: keep the start where it is (Ipopt's
#: default pushes it 1 % into the bounds).  Measured on corner.yaml refined from 10 to 20
#: intervals/s: 32 -> 21 iterations; a smaller mu_init, monotone or not, did not help.
WARM_IPOPT = {"bound_push": 1e-9, "bound_frac": 1e-9}
#: Ipopt options of the mean-square solves (not the minimax ones, whose optimum is the
#: infeasibility evidence): stop once three iterates in a row are feasible and complementary
#: to 1e-5 (scaled) and change the objective by less than 1e-5 of it — a plan that good is
#: certified or not by re-simulation either way.  The figure-eight's NLP: 26 iterations, 45 s,
#: objective 1e-4 above the 193-iteration, 316 s optimum (the rest are line-search-limited
#: steps at the smallest barrier parameter).
ACCEPTABLE_IPOPT = {"acceptable_tol": 1e-2, "acceptable_iter": 3,
                    "acceptable_constr_viol_tol": 1e-5, "acceptable_compl_inf_tol": 1e-5,
                    "acceptable_obj_change_tol": 1e-5}
#: refine while the plan and its re-simulation differ by more than this fraction of tolerance
REFINE_FRACTION = 0.1
#: a plan whose servo spline oversteps a tail limit between the frames by at most this fraction
#: of the limit (and fails nothing else) is solved again with that limit tightened
#: (:meth:`fishocp.search.feasibility.Search._repair`): the case that came back undecided
#: overstepped 200 deg/s by 0.36 deg/s (0.18 %); more than this is a plan outside its limits
REPAIR_MAX_FRACTION = 0.05
#: the certificate's path samples are at least this dense [Hz]
CERTIFY_RATE_HZ = 100.0
#: when stderr is not a terminal, Ipopt's progress is a line this often [s]
PROGRESS_EVERY_S = 10.0
#: progress shows the objective once the iterate's constraint violation (scaled) is below this
#: (Ipopt's own default constr_viol_tol); before, the objective of an iterate that does not
#: keep the model's equations means nothing
PROGRESS_FEASIBLE = 1e-4
#: when the best tail's executed frames leave the path by more than FAR_FACTOR × tolerance,
#: at most FAR_STARTS starts are made (another local optimum that many times closer is not
#: what the extra starts look for; on a line at 0.15 m/s, 105 x the tolerance, six more starts
#: at 400 intervals took 2 min 40 s and all found the same 1.05 m)
FAR_FACTOR = 3.0
FAR_STARTS = 3
#: a probe (``method["probe"]``: one of several variants of a problem tried in a row, such as
#: the run-ups of ``runup_s: auto``) is refined and minimaxed only when its plan comes within
#: this many tolerances of the path: farther, it is evidence enough that the variant fails
PROBE_NEAR = 3.0
#: the further starts' stroke frequencies [Hz] (a free tail or a free frequency), tried
#: nearest 2 Hz first (the fullest strokes near the stall bound at about 2 Hz are where the
#: fish turns tightest and swims fastest within a 200 deg/s servo)
STROKE_FREQUENCIES_HZ = (0.5, 0.75, 1.5, 2.0, 2.5, 3.0, 4.0)
#: the turning strokes' frequencies [Hz] (the tail frequency among them for a fixed one)
TURNING_FREQUENCIES_HZ = (1.0, 2.0, 1.5, 2.5)
#: a frequency is tried only where the limits leave a stroke of at least this fraction of half
#: the stall range
MIN_STROKE_FRACTION = 0.25
#: a plan "strokes" when its tail sweeps at least this fraction of the stall range, or reaches
#: this fraction of the servo's rate limit: the early stop far outside the tolerance needs it
#: (a tail that barely moves is no evidence that no stroke swims the path)
STROKE_EVIDENCE_FRACTION = 0.4
#: far outside the tolerance, the search goes on while the last starts bring the best plan
#: at least this fraction closer
FAR_IMPROVEMENT = 0.1
#: nearer, the starts end once the last AGREE_STARTS of them (each from another guess) found
#: plans within AGREE_SPREAD of each other, all more than AGREE_MARGIN outside the tolerance:
#: corner.yaml's eight starts all found 11.7-12.4 mm (the old search made all eight, 579 s)
AGREE_STARTS = 4
AGREE_SPREAD = 0.05
AGREE_MARGIN = 0.1
#: how every geometric fact (facts.geometric_facts: what the tank or a speed limit makes
#: impossible before any solve) begins; the short verdict line puts such a fact first
GEOMETRIC_FACT = "the desired path "

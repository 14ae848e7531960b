# Body-fitter configuration (`fit::FitConfig`): `bodyfuse fit --config fit.yaml`,
# `bodyfuse run|eval --fit-config fit.yaml`. Every field and every section is optional; the
# values below are the defaults (tests/fit.rs checks that this file parses to exactly the
# defaults). Lengths in metres. Unknown fields are an error.

# Data term: each cloud point (subsampled per part) against the nearest model vertex of the same
# part (vertices decimated on a voxel grid), one-sided.
data:
  max_points_per_part: 64
  anchor_voxel_m: 0.015
  residual: point_to_plane      # point_to_plane | point_to_vertex (SegFit's Chamfer)
  kernel: geman_mc_clure        # l2 | huber | geman_mc_clure
  robust_scale_m: 0.04          # Huber's delta / Geman-McClure's sigma
  # Clothing: after the symmetric fit has converged, `clothing_rounds` more rounds count points
  # lying outside the body (beyond `outside_band_m`) with `outside_weight`, so the naked body is
  # fitted to the inner envelope of a clothed cloud. outside_weight: 1 = symmetric.
  outside_weight: 0.3
  outside_band_m: 0.0
  clothing_rounds: 2
  bidirectional_weight: 0.0     # model-to-cloud term (seed 001 eq. 9); 0 = one-sided
  bidirectional_max_m: 0.05     # an anchor counts in it only when a same-part cloud point is this near

# Priors (the data term is a mean of squared distances, so weights read as m² per unit).
priors:
  pose_reg_weight: 2.0e-5       # ‖θ − θ₀‖², θ₀ = initialisation or warm start
  pose_prior_weight: 1.0e-5     # (θ − μ)ᵀP(θ − μ), the pose prior learned from the simulator's sampler, per joint scaled down as its part is seen (0 = off)
  hold_unseen_weight: 1.0e-3    # warm fits: ‖θ − θ_previous‖² per joint, times the prior's share for it (1 = no camera sees the segment): a lost limb keeps its last pose (0 = off)
  shape_reg_weight: 1.0e-6      # ‖β‖²
  joint_limit_weight: 0.01      # hinge on joint-angle magnitudes beyond per-joint limits
  centroid_pose_reg_weight: 0.001   # centroid stage: towards the prior's mean pose (the rest pose without a prior)

# Optimiser.
optimiser:
  kind: levenberg_marquardt     # levenberg_marquardt | adam (SegFit's)
  adam_lr: 0.02
  outer_iterations: 6           # correspondence rounds of the full fit
  warm_outer_iterations: 3      # ...when warm-started from the track's previous fit
  warm_single_stage: false      # warm fits: the prior's mixture from the first stage, second stage only to re-fit on refined labels
  screen_outer_iterations: 6    # rounds of the short fits that screen several starts
  inner_iterations: 2           # optimiser steps per round
  centroid_iterations: 6        # steps of the centroid stage (§3.4)
  rel_tolerance: 0.0001         # stop when a step changes the cost by less than this fraction
  seed: 7                       # point subsampling

# Several persons of a frame.
multi_person:
  # A person whose first fit has at least `contact_min_vertices` vertices inside another's body
  # is re-fitted (warm) with a penetration penalty.
  penetration_weight: 1.0
  contact_min_vertices: 10
  contact_outer_iterations: 3
  # Points of a limb part that the person holding them does not explain (farther than
  # limb_unexplained_m from the fitted part) go to another person who has none of that part,
  # when their centroid is within limb_claim_reach_m of that person's parent part and nearer to
  # it than to the holder's; that person is fitted again from its part centroids. Where two
  # people touch, fusion can give one person's shin to the other. 0 disables.
  limb_claim_reach_m: 0.35
  limb_unexplained_m: 0.08

# Label refinement from the fitted body (§3.6).
refinement:
  keep_radius_m: 0.03           # a point keeps its label when a vertex of that part is this much farther than its nearest vertex
  max_distance_m: 0.1           # points farther from the body become 0 (unless their class is trusted)
  explain_distance_m: 0.05      # a point farther from the body whose label the fit does not confirm keeps it (the fit does not explain it); .inf = nearest vertex (SegFit)
  trust_agreement: 0.9          # classes agreeing with the fit this often keep their labels
  claim_distance_m: 0.03        # run/eval: background points this near a fitted body take its part (m); 0 = off
  relabel_refit_min_fraction: 0.1  # re-fit, warm, on the refined labels when this fraction changed (a noisy parser such as BodyPix; > 1: never)

# Research switches (seed 000 Table 2 ablations: full | no_parts | no_centroid_init | centroid_only).
research:
  ablation: full
  sides: test                   # test (fit as labelled and side-free, keep the better score) | auto (resolve when the labels have no right side) | as_labelled | resolve
  robust_start_m: 0.05          # cold fits: also start from the parts' median centroids when a part's mean is this far from its median (m); 0 = off
  side_test_weight: 0.5         # test score: added per point whose nearest fitted vertex is on the other side from its label
  side_test_margin: 0.02        # the side-free fit must lower the score by this fraction
  limb_test: true               # re-fit each limb from the prior's mean pose; keep it where the test score is lower
  limb_test_margin: 0.01        # a limb re-fit must lower the score by this fraction
  limb_test_min_seen_through: 0.05  # warm fits: test a limb only when this fraction of its vertices is in seen-through space
  side_test_min_seen_through: 0.04  # warm fits: fit side-free only when this fraction of the fit as labelled is seen through
  free_space_weight: 2.0        # test score: weight of the fraction of the body's vertices a depth camera saw through (0 = off)
  free_space_tolerance_m: 0.1   # a camera saw through a vertex when its measured depth lies this far beyond it (m)
  free_space_fit_weight: 0.0    # free space as a term of the fit: seen-through vertices pulled sideways out of it (0 = off; measured, left off)
  free_space_radius_px: 20      # ...to the nearest depth pixel within this many that did not see through them
  free_space_margin_px: 1       # ...only where every pixel within this many of the vertex's saw through it
  fit_betas: true
  free_joints: null             # null = the model's body joints; or a list of joint names

# bodyfuse pipeline config: `bodyfuse run <recording> --config examples/run.yaml`
# (and `bodyfuse eval`). Every field is optional; the values below are the defaults.
# Units: metres, pixels. Unknown fields are an error.

# Depth accepted by back-projection (along the depth camera's optical axis).
depth_limits:
  min_depth_m: 0.2
  max_depth_m: 8.0

# Depth-edge filter: depth pixels at a depth discontinuity (flying / mixed pixels between a
# person and what is behind) are dropped before back-projection. Off by default: on the
# simulator it cleans the fused labels a little but makes the fits worse (docs/results.md).
depth_edges:
  enabled: false
  # Neighbouring depths differing by more than this fraction of the nearer one form an edge.
  relative_jump: 0.1
  # Pixels within this many pixels of an edge pixel are dropped too.
  radius_px: 0

# 2D parsing. whole_frame: the parser sees the whole colour image (resized to its input) while
# the detector runs beside it. per_person: detection first, then one crop per kept detection
# (the box grown by crop_margin on each side, widened to the crop's aspect ratio) resampled to
# crop_width_px x crop_height_px; each pixel's label comes from the crop with the highest person
# logit there, carrying that detection's instance. auto: per_person for colour images whose
# longer side is at least auto_min_long_side_px (1920x1080), whole_frame for smaller ones.
parsing:
  mode: auto
  auto_min_long_side_px: 1280
  crop_margin: 0.1
  crop_width_px: 257
  crop_height_px: 385
  # All crops of a view in one model run (when the model's batch size is free).
  batch: true
  # Fusion takes each body point's person detection from the crop that labelled it (off: the
  # crops only give labels, and fusion's overlap rules decide as after whole-frame parsing).
  use_instances: false

# Person detections scoring below this are ignored.
min_detection_score: 0.3

# Tracking persons across frame sets (track ids name the outputs and the Rerun entities).
tracking:
  # A person continues the live track whose last body centroid is nearest, within this (m).
  max_distance_m: 0.5
  # A track ends after this many frame sets without its person.
  max_missed_frames: 15
  # The fit is warm-started from the track's previous fit when the track was seen in the
  # previous frame set and moved less than this (m).
  warm_start_max_distance_m: 0.3

# Relabel the fused cloud from the fitted bodies (frames/<frame>_refined.ply, eval's
# segmentation.refined); skipped when nothing uses it (a service without frame files, bench).
refine_labels: true

# Voxel edge for the background of the written scene cloud (frames/<frame>.ply); 0 = all points.
scene_voxel_size_m: 0.02

# Multi-view fusion (seed 003 §III-C).
fusion:
  # Multi-view box refinement. false: the views are only concatenated (the seed's baseline).
  mvr: true
  # Algorithm 1: part regions (contours) smaller than this (pixels²) are ignored.
  min_contour_area_px: 20.0
  # meanDepth window half-size (pixels), doubled up to 3 times when it holds no depth of the part.
  mean_depth_radius_px: 3
  # A part centre farther than this from its person's mean is an outlier...
  max_part_distance_m: 1.1
  # ...relaxed for lower arms, hands, lower legs and feet.
  max_lower_limb_distance_m: 1.5
  # Growth of each 3D person box beyond its part centres.
  box_margin_m: 0.35
  # Boxes of different views whose means are closer than this are the same person.
  merge_distance_m: 0.6
  # ...or whose centres of the parts they share are closer than this (median over those parts).
  merge_part_distance_m: 0.35
  # Overlapping boxes of people close together. part_aware: a part centre inside several 2D
  # detections goes to the one where that part usually sits (head at the top, feet at the
  # bottom); a point inside several 3D person boxes goes, of the persons whose detections in its
  # own view hold its pixel, to the one whose centroid of the same part is nearest. nearest_box_centre: seed 003's rule (nearest box centre) for both.
  overlap: part_aware
  # part_aware only: a part region inside several detection boxes also weighs the detection that
  # the rest of its depth-continuous piece of the view went to (pixels linked where their depth
  # steps by < 2 cm + 1.5 % and their parts could be one body's surface). See README.
  pieces: true
  # Per-person voxel down-sampling edge; 0 disables it.
  voxel_size_m: 0.01
  # Statistical outlier filter on each person's cloud: drop points whose mean distance to their
  # k nearest neighbours exceeds the cloud's mean of that by std_ratio standard deviations.
  # Off by default (on the simulator it removes as much true body as false).
  outlier:
    enabled: false
    k: 8
    std_ratio: 3.0
    # ...but points whose mean neighbour distance is below this (metres) are always kept.
    min_threshold_m: 0.08
    # The filter runs on 2-cm cells of the person's cloud (each point takes its cell's verdict):
    # 4x cheaper than on the 1-cm voxels. 0 = on the voxel_size_m cloud itself.
    cell_m: 0.02
  # Persons with fewer fused points are dropped (spurious boxes).
  min_person_points: 50
  # ...and persons with fewer head + torso points, or no head/torso part region among their
  # part centres (an object taken for limbs); 0 = off.
  min_core_points: 50
  # Multi-view label completion: a point its colour camera did not see (rgb 0, no label) inside
  # a person's box takes the majority part of other cameras' body points in its cell (metres;
  # about the point spacing; 0 = off).
  label_transfer_cell_m: 0.015
  # Parts need this many points for a centroid and a PCA ellipsoid.
  min_part_points: 10
  # Ellipsoid semi-axes in standard deviations along each principal axis.
  ellipsoid_sigma: 2.0
  # Where the fused points' part labels come from. hard: each point keeps its own view's argmax
  # label. soft: the camera stage keeps BodyPix's probabilities (P(person) and the top 3 parts
  # per pixel, whole-frame parsing; sent to the fusion node in view format version 2), and each
  # body point takes the part of the largest sum over the views of their mean weighted
  # log-probability in its cell (see README, "Soft labels").
  labels: hard
  # Soft label fusion (labels: soft).
  soft:
    # Edge of the cells in which the views' distributions are fused (metres).
    cell_m: 0.02
    # Probabilities are floored at this before their logarithm.
    min_probability: 0.01
    # Depth weight: a point farther than this from its camera weighs (this / distance)²
    # (metres; 0 = off).
    depth_reference_m: 0.0
    # Viewing-angle weight: |cos| between surface normal and ray (floored at 0.1).
    viewing_angle: false
    # Depth-edge weight: a point d depth pixels from a depth jump (depth_edges.relative_jump) or
    # a pixel without depth weighs min(1, (d + 1) / edge_ramp_px); 0 = off.
    edge_ramp_px: 0
    # A cell whose fused distribution favours background makes its body points outliers.
    background_wins: false

# The tracked bodies as a prior on the parser's labels (issue 17 item 3): the previous frame
# set's trusted fits are rendered into every depth camera; a body-labelled point that no
# predicted body explains (not at its pixel's rendered depth and farther than
# max_body_distance_m from every body) but within max_reach_m of one becomes background.
# Then the fused cloud's points near their person's predicted body take its part and side,
# and background points on it join the person (the fit still reads the parser's parts).
# Needs the fit; nothing happens on the first frame set (docs/results.md, "The tracked body
# as a prior").
prior:
  enabled: true
  # A point this close to its pixel's rendered surface, along the depth camera's axis (m), is explained.
  depth_tolerance_m: 0.05
  # A point this close to a predicted body's vertices (m) is explained.
  max_body_distance_m: 0.15
  # Unexplained points farther than this from every predicted body are left alone (m).
  max_reach_m: 0.4
  # A fit is a prior for the next frame set when its median residual is at most this (m)...
  max_fit_residual_m: 0.03
  # ...and it relabelled at most this fraction of its points.
  max_relabelled_fraction: 0.4
  # A track whose prior explained less than this fraction of its fused body points gets none next frame set.
  min_explained_fraction: 0.5
  # The part half: fused body points within part_distance_m of their person's predicted body
  # take its part, with its side...
  parts: true
  part_distance_m: 0.1
  # ...except where a vertex of the parser's part lies within this beyond the nearest (m; 0: always the body's).
  part_keep_radius_m: 0.0
  # Background points this close to a predicted body (m) join its person with its part (beside
  # a foot only 4 cm or more above the body's soles); 0 = off.
  claim_distance_m: 0.05

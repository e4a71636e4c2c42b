# Registration parameters (predator_ros.registration.RegistrationConfig.from_yaml(path, "registration")).
# Distances in metres; defaults are multiples of the KITTI voxel V = 0.3 m. These are the defaults.
registration:
  # Interest points: prob_om (probability ~ overlap x matchability, the paper's choice) | rand | topk.
  sampling: prob_om
  # Points drawn per cloud, >= 3 (chosen by the back-end sweep in docs/BENCHMARKS.md).
  num_samples: 2500
  # true: mutual nearest neighbours only; false: union of both directions' nearest neighbours.
  mutual: true
  # Seeds sampling and RANSAC so results repeat; null for a fresh random draw each call.
  seed: 0
  # Robust estimator: ransac (Open3D) | robin_gnc (KISS-Matcher's ROBIN max clique + GNC, pip kiss-matcher);
  # either way num_inliers counts the correspondences within ransac_distance of the final estimate.
  estimator: robin_gnc
  # Noise bound of robin_gnc's consistency test and GNC solver, metres (> 0).
  robin_noise_bound: 0.3
  # RANSAC inlier threshold (> 0, 2 V), sample size (>= 3), iteration cap and confidence in (0, 1).
  ransac_distance: 0.6
  ransac_n: 3
  ransac_max_iterations: 50000
  ransac_confidence: 0.999
  # Reject hypotheses whose edge lengths differ by more than this similarity, 0..1 (0 disables).
  edge_length_check: 0.9
  # Refinement from the RANSAC pose: none | point_to_plane | gicp; correspondence distance > 0; iterations >= 1.
  refinement: point_to_plane
  refine_distance: 0.6
  refine_max_iterations: 30
  # Classical methods voxelise at voxel_size (> 0); PREDATOR uses its model's V.
  voxel_size: 0.3
  # Normals / GICP covariances: radius (> 0, 2.5 V) and neighbour cap (>= 3).
  normal_radius: 0.75
  normal_max_nn: 30
  # FPFH support radius (> 0, 10 V) and neighbour cap (>= 10).
  fpfh_radius: 3.0
  fpfh_max_nn: 100
  # Fewest points a cloud may have, in the input and after voxelisation (>= ransac_n).
  min_points: 100

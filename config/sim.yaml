# Simulated cell: the default stereo rig, cross-laser projector, lighting and sensor.
# Frames: everything in the left camera optical frame (z forward, x right, y down), metres, degrees
# where a key says _deg.
rig_calibration: stereo.yaml        # relative to this file
working_distance: 0.35              # nominal distance of the end face from the rig (m)

laser:
  position: [0.055, -0.035, 0.0]    # projector exit pupil, between the cameras and 35 mm above them
  aim_distance: 0.35                # aimed at the nominal face centre at this working distance (m)
  cross_angle_deg: 45.0             # angle of line 1 to the baseline; line 2 is at +90 deg
  fan_angle_deg: 36.0               # full fan angle of each line
  waist_sigma: 0.00012              # Gaussian 1-sigma half-width of the line at the projector (m)
  rayleigh_range: 0.20              # distance over which the width grows by sqrt(2) (m)
  peak_irradiance: 3.0              # line peak at working distance, normal incidence (x ambient)
  speckle_contrast: 0.35            # std/mean of the speckle pattern (1 = fully developed)
  speckle_grain_px: 1.0             # speckle grain size (1-sigma, pixels)

lighting:
  ambient: 1.0                      # irradiance of the room light on a surface facing it
  direction: [0.2, -0.6, -0.8]      # direction toward the room light (mostly from above the rig)
  diffuse_fraction: 0.4             # share of the ambient light that comes from all directions

sensor:
  exposure: 0.45                    # 255 * exposure DN for a white surface under ambient 1
  full_well_e: 10000.0              # electrons at 255 DN
  read_noise_e: 8.0                 # read noise (electrons, 1 sigma)
  black_level_dn: 2.0
  blur_sigma_px: 0.6                # lens blur (Gaussian 1-sigma, pixels)
  supersample: 2                    # ray samples per pixel side (anti-aliasing)

background:
  distance: 0.60                    # plane at this depth along the left optical axis (m)
  normal: [0.0, 0.05, -1.0]         # facing the cameras, slightly tilted
  albedo: 0.35
  texture_scale: 0.004              # size of the background's mottled texture (m)
  specular: 0.6                     # laser glints on the (slightly glossy) table/background
  shininess: 60.0

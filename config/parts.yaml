# Part table: cylindrical textile parts the cell handles. Metres.
#   radius          outer radius of the end face (rim)
#   fillet_radius   radius of the rounded edge between end face and side surface
#   bore_radius     radius of the central bore (0: none)
#   length          axial length of the cylinder behind the end face
#   albedo          diffuse reflectance of the end face; side_albedo of the side surface
#   ring_period     radial period of the wound layers seen on the end face; ring_contrast their depth
parts:
  unwinding_disk:
    radius: 0.070
    fillet_radius: 0.004
    bore_radius: 0.0
    length: 0.030
    albedo: 0.80
    side_albedo: 0.65
    ring_period: 0.0012
    ring_contrast: 0.12
  cloth_roll:
    radius: 0.055
    fillet_radius: 0.003
    bore_radius: 0.0
    length: 0.250
    albedo: 0.70
    side_albedo: 0.60
    ring_period: 0.0008
    ring_contrast: 0.18
  bobbin:
    radius: 0.035
    fillet_radius: 0.002
    bore_radius: 0.011
    length: 0.120
    albedo: 0.85
    side_albedo: 0.75
    ring_period: 0.0005
    ring_contrast: 0.10

# Grant County International (KMWH), runway 04: the study's runway (companion/geometry.KMWH_04).
# Either threshold + far_end, or threshold + heading_deg (true, clockwise from north) + length_m.
name: KMWH 04
threshold: {lat_deg: 47.196890, lon_deg: -119.332600}
heading_deg: 53.7
length_m: 2982.0
width_m: 20.0
elevation_m: 360.0

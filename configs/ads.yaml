# The lane-keeping ADS (the study's second case study) on the lake circuit: see docs/SIMULATOR.md.
# Keys not given here take the built-in defaults (configs/monitor.yaml documents every key).
version: 1

# A closed circuit (GeoJSON LineString; width, corner radius and elevation in its properties).
track: tracks/lake_circuit.geojson

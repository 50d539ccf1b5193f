# The lane-keeping ADS (the study's second case study) on the lake circuit, monitored live:
#   companion --conn udp:14550 --config configs/ads.yaml
#   companion sim --conn udpout:127.0.0.1:14550 --case ads --weather fog --intensity 90 \
#       --profile ardupilot-rover            # the emulated car, for trying it (docs/SIMULATOR.md)
# Keys not given here take the built-in defaults (configs/monitor.yaml documents every key).
version: 1

# A closed circuit (GeoJSON LineString; width, corner radius and elevation in its properties).
# cte and he are measured against the local tangent, continuously round the lap.
track: tracks/lake_circuit.geojson

requirements:
  cte:
    threshold_m: 5.0          # |cte| >= 5 m: under 0.5 m of clearance to the edge (the study's)
    model: "default:ads"      # the shipped ADS TFT (models/defaults/): h 3, cm 1, 1 s steps
    action: intervene
    policy: {}                # the top-level policy (the built-in cte policy is the taxiing
                              # aircraft's, chosen on its data: docs/ALARMS.md)
  he:
    enabled: false            # the study's ADS has one requirement
    policy: {}

action:
  profile: ardupilot-rover
  action: hold                # Rover HOLD: throttle off, brake to a stop

scenario:                     # the forecaster's static inputs besides the start cte
  weather: fog                # clear | fog | rain | snow (from a weather service or the driver)
  intensity_pct: 90.0         # 0..100

fusion:                       # a car at 10 m/s weaving on a poor estimate, not a taxiing aircraft:
  lateral_accel_sigma_mps2: 3.0  # its acceleration across the lane (ArduRover SITL in fog 90:
  yaw_accel_sigma_degps2: 30.0   # median 1.0, p90 3.6, max 5.4 m/s/s); at the taxiing default
                              # (0.5) GPS fixes were rejected as glitches and the fusion reset

mavlink:
  estimator:
    steer_name: ADS_SA        # the Dave-2-like estimator's steering angle, deg (> 0 left),
                              # one NAMED_VALUE_FLOAT per camera frame

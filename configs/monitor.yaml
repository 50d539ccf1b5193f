# Companion monitor settings (companion/config.py). Every key is optional except where noted;
# the values below are the defaults. Unknown keys and bad values are rejected at start-up.
version: 1

# A runway file (relative to this file) or an inline mapping with the same keys.
runway: runway_kmwh.yaml

requirements:
  cte:
    enabled: true
    threshold_m: 5.0          # violation when |cte| >= 5 m
    model: "default:cte"      # the shipped model, or a path to a model artifact
    action: intervene         # intervene: escalation sends the action below | warn: alerts only
    # This requirement's own policy: keys overriding the top-level `policy` below ({} = the
    # top-level one). cte: q0.975 (recall >= 0.999 on a held-out seed, fewer false warnings
    # than q0.995); online adaptation of its threshold by at most 0.1 m a step, 1.5 m in all.
    # The stop gate (intervene_quantile and the stopping model) alone decides when the action
    # comes: no wait after the WARNING, and the WARNING's debounce (2 predicted cycles) does
    # not hold the action back (debounce_holds_action: false). Through ArduRover SITL the two
    # control periods such waits cost let a third of the drifts cross 5 m (docs/SITL.md).
    policy: {quantile: 0.975, debounce_cycles: 2, debounce_holds_action: false,
             escalate_after_s: 0.0, adapt_step: 0.1, adapt_bound: 1.5}
  he:
    enabled: true
    threshold_deg: 5.0        # violation when |he| >= 5 deg
    model: "default:he"
    action: warn              # he warns only: its forecaster is too imprecise for a stop
    # he: q0.95 (its F3 >= 0.85 with precision >= 0.5), two predicted cycles before the
    # WARNING (half the false warnings; median lead 1.0 s instead of 1.8 s), adaptation by at
    # most 0.2 deg a step, 3 deg in all (docs/ALARMS.md).
    policy: {quantile: 0.95, debounce_cycles: 2, adapt_step: 0.2, adapt_bound: 3.0}

# The alert policy of every requirement, unless its `requirements.<r>.policy` says otherwise.
policy:
  quantile: 0.995             # decision quantile: alarm when its max over the horizon >= 0
  debounce_cycles: 2          # consecutive predicted cycles before the WARNING
  debounce_holds_action: true # false: the debounce holds back the WARNING only, an action the
                              # stop gate says is due comes in the first predicted cycle
  hysteresis_cycles: 5        # consecutive clear cycles before INFO "clear"
  cooldown_s: 10.0            # at most one WARNING per requirement in this time
  escalate: true              # escalate to CRITICAL + the action below
  escalate_after_s: 1.0       # ... when the prediction persists this long after the WARNING
  escalate_within_s: 1.0      # ... or at once when the breach is predicted this soon
  escalate_on_violation: true # ... or when a violation is actually happening while warned
  intervene_quantile: 0.95    # stricter rule for the action: this quantile must also predict
                              # the breach ("persists"/"imminent"); 0 = off
  intervene_cycles: 1         # ... for this many consecutive cycles
  intervene_within_s: 2.0     # stopping.model constant only: its breach within this time (s);
                              # 0 = anywhere in the horizon
  intervene_margin: 0.0       # ... and |metric| >= threshold - margin (m / deg); 0 = off
  adapt_step: 0.0             # online adaptation of the decision threshold (conformal quantile
                              # tracking): largest change per realised step (m / deg); 0 = off
  adapt_bound: 0.0            # ... and largest offset from the model's forecast (m / deg)

action:
  profile: ardupilot-plane    # ardupilot-rover | ardupilot-plane | px4
  action: manual              # rover/px4: hold | disarm | warn; plane: manual | disarm | warn
                              # (warn = warn-only: alerts, no command)
                              # Plane default MANUAL, from ArduPlane SITL (plane-steering,
                              # docs/SITL.md): a pilot 1 s late turns it back within ~0.45 m
                              # more lateral travel; disarm cannot steer (15.7 m straight on
                              # from 5 m/s) and is refused while moving unless forced.

# How the vehicle stops after the action (companion/stopping.py): the intervention quantile's
# breach (interpolated) must come no sooner than latency + the stop's equivalent time (travel
# / speed) + one control period. Measured in ArduPilot SITL (bench/sitl_calibrate.py,
# docs/SITL.md): rover HOLD coasts, tau 1.9 s (~10 m from 5 m/s): needs 4.2 s with margin_s.
stopping:
  model: measured             # measured (the profile+action's SITL model) | coast | brake |
                              # pilot | constant (the old rule: policy.intervene_within_s)
  dead_time_s: null           # coast/brake: from the mode switch to the decay; pilot: reaction (s)
  tau_s: null                 # coast: speed time constant; pilot: recovery equivalent time (s)
  decel_mps2: null            # brake: constant deceleration (required for brake)
  latency_s: 0.1              # command to autopilot (s)
  margin_s: 1.0               # extra time for what the model leaves out: the heading still
                              # turning toward the edge while it slows, the forecast's error
                              # (SITL: without it a third of the HOLDs ended 0.01-0.7 m past)
  learn: true                 # refine tau from the stops the monitor observes
  prior_stops: 3.0            # weight of the configured model against the observed stops

control:
  mode: on-estimator          # on-estimator | fixed-rate
  rate_hz: 10.0               # fixed-rate cycle rate

health:
  telemetry_timeout_s: 1.0    # no GLOBAL_POSITION_INT this long -> telemetry stale
  estimator_timeout_s: 2.5    # no estimator output this long -> estimator silent (> 2 periods at 1 Hz)
  forecaster_deadline_ms: 20.0
  glitch_window_s: 5.0

fusion:
  gps_sigma_m: 0.5
  gps_vel_sigma_mps: 0.2
  heading_sigma_deg: 1.0
  lateral_accel_sigma_mps2: 0.5
  yaw_accel_sigma_degps2: 5.0
  gate_sigma: 4.0             # Mahalanobis gate: fixes further than this are rejected
  max_rejects: 5              # consecutive rejections -> filter reset (fusion diverged)
  coast_s: 2.0                # fused state usable this long without an accepted fix
  max_cte_sd_m: 3.0
  course_min_speed_mps: 2.0   # heading from the course over ground above this speed (m/s;
                              # 0 = EKF yaw only): ArduRover's EKF yaw reads 1-2 deg off in SITL

tracker:
  start_speed_mps: 1.0
  stop_speed_mps: 0.3
  stop_hold_s: 3.0
  lateral_margin_m: 5.0
  longitudinal_margin_m: 100.0
  night_sun_elevation_deg: -6.0

scenario:
  cloud: none                 # none | low | moderate | high (static model covariate)
  period: auto                # auto (from UTC and sun elevation) | morning | afternoon | night
  period_fallback: afternoon  # used while no SYSTEM_TIME has been received

mavlink:
  component_id: 191           # 191-194 (MAV_COMP_ID_ONBOARD_COMPUTER..4)
  signing_key: null           # path to a 32-byte key file for MAVLink 2 signing
  autopilot_sysid: null       # the autopilot to monitor and command (null: the first vehicle heard)
  follow_new_autopilot: false # true: when it is silent 3 s, follow the next vehicle heard (announced)
  estimator:
    transport: named_value_float   # named_value_float | debug_vect
    cte_name: ACT_CTE
    he_name: ACT_HE
    debug_vect_name: ACT
    he_unit: deg              # deg | rad (unit of he on the wire)
    source_system: null

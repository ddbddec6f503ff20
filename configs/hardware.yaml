# The prototype's boards, links and safety limits (hardware/config.py documents each field).
sensor:
  protocol: framed          # framed: the project's firmware (hardware/PROTOCOL.md); anyskin: stock boards
  chips_per_module: 5       # AnySkin / ReSkin module: five MLX90393
  modules: 2                # rearfoot and forefoot on one board (eFlesh-style ten chips)
  chip_order: null          # stream position -> pipeline position, if the board orders chips otherwise
  max_field_uT: 50000.0     # MLX90393 full scale: larger values are corrupt
  temperature_range_degC: [-40.0, 125.0]
  baud: 115200              # nominal: native USB ignores it; a real UART caps 82-byte frames near 140 Hz
safety:
  safe_damper_deg: 135.0    # mid damping: the ankle neither collapses nor locks
  watchdog_s: 0.05          # no valid frame this long: safe setting (issue default)
  healthy_frames_to_recover: 5
  max_rate_deg_per_s: 400.0 # the servo's own speed: faster commands only strain the gear
link:
  read_timeout_s: 0.001
  write_timeout_s: 0.01
  reconnect_interval_s: 0.5
loop_rate_hz: 100.0
log_flush_every: 10         # cycles between log flushes: a crash loses at most 0.1 s of log
ankle_angle_in_frames: true # the project's board carries the ankle encoder in each frame

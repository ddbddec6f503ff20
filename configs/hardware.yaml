# The prototype's boards, links and safety limits (hardware/hardware_config.py documents each field).
sensor:
  protocol: framed          # framed: the project's firmware (hardware/PROTOCOL.md); anyskin: stock boards
  chips_per_module: 5       # AnySkin / ReSkin module: five MLX90393
  modules: 2                # rearfoot and forefoot on one board (eFlesh-style ten chips)
  chip_order: null          # stream position -> pipeline position, if the board orders chips otherwise
  max_field_uT: 50000.0     # MLX90393 full scale: larger values are corrupt
  temperature_range_degC: [-40.0, 125.0]
  baud: 500000              # the streamer's UART (native USB ignores it): 177-byte 10-chip packets take 3.5 ms
servo:                      # the prototype's servo as built: the guard clamps to it, and a deploy
  travel_deg: 120.0         # under a config (or bundle) that assumes another servo is refused
  gear_ratio: 2.25          # valve degrees per servo degree (0..270 valve over -60..60 servo)
  slew_deg_per_s: 400.0     # the servo's own speed (servo deg/s): safety.max_rate_deg_per_s may not exceed it
  baud: 115200              # the servo board's UART (15-byte commands: 1.3 ms)
safety:                     # angles: valve degrees 0..270 here; the servo is sent -60..60 (the gear maps them)
  safe_damper_deg: 135.0    # mid damping: the ankle neither collapses nor locks (servo 0 deg)
  watchdog_s: 0.05          # seconds (at most 0.5): no fresh frame this long: safe setting (the loop wakes at the expiry)
  healthy_frames_to_recover: 5
  max_rate_deg_per_s: 400.0 # servo deg/s, at most servo.slew_deg_per_s: faster commands only strain the gear
  frame_window_s: 0.05      # seconds (0 < s <= 0.5): a frame's board time must stay this close to the host's clock
link:
  read_timeout_s: 0.001
  write_timeout_s: 0.01     # seconds; read and write timeouts at most safety.watchdog_s
  reconnect_interval_s: 0.5 # reopening a lost port runs on a helper thread, never in the loop
  connect_timeout_s: 10.0   # a port not there by then at start-up: the deploy stops, naming it
  handshake_timeout_s: 4.0  # the servo board's WELCOME to the start-up HELLO (an Uno resets on open)
  ack_timeout_s: 0.25       # commands unacknowledged this long: HELLO again (the board restarted)
view:                       # --view web
  host: 127.0.0.1           # local only
  port: 8765                # 0: any free port (the address is printed)
  update_hz: 20.0           # pushes to the page per second
  history_s: 10.0           # seconds of force history in the plot
loop_rate_hz: 100.0         # the tick: a cycle runs per fresh frame, and at least this often without
realtime_priority: 0        # SCHED_FIFO priority of deploy/emulate (0: off); 10 on a busy host (needs the right)
cpu_wakeup_latency_us: 0    # deploy holds /dev/cpu_dma_latency at this: 0, idle CPUs poll, which p99 <= 1 ms frame-to-command needs (docs/hardware-latency.md); null: no request (saves power); needs the right, else one line says so
log_flush_every: 10         # cycles between log flushes: a crash loses at most 0.1 s of log
ankle_angle_in_frames: true # the project's board carries the ankle encoder in each frame

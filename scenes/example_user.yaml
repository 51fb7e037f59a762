# Example user scene: your own drone clip with its telemetry (see footage/README.md).
# Paths are relative to this file. Copy it to scenes/<name>.yaml and edit.
name: example_user
description: Your own drone footage (a DJI clip with its .SRT, or a clip with an ArduPilot/PX4 .tlog)
kind: user
camera:
  dfov_deg: 82.1            # or hfov_deg, or fx/fy/cx/cy (+ distortion) from a calibration
fps: 30
sequence_length: 120        # n_sequences defaults to as many as fit in the clip
allowed_classes: [paved, grass]
user:
  clip: ../footage/example_user/DJI_0001.MP4
  telemetry: ../footage/example_user/DJI_0001.SRT   # or flight.tlog
  # a file without height or gimbal pitch: give what you flew (stated as user-given)
  # telemetry: {file: ../footage/example_user/DJI_0001.SRT, altitude_m: 50, pitch_deg: -30}
  time_offset_s: 0.0        # telemetry time of video frame 0
  mount_pitch_deg: -90      # only used when the log has no gimbal attitude
  ground:
    segmenter: classical    # or mask_image: mask.png | mask_video: labels.mkv | model: ground-seg.pt
    classes: {0: other, 1: paved, 2: grass}
    ground_z_m: 0.0

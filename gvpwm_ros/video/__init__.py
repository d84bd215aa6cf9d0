"""Video plans: where they come from (oracle, motion blur, synthetic zero-shot failures, files) and how they are
aligned to the world model in space and time. See README.md in this folder.

    plan = make_video_plan(task, "mb5", resolution=64)      # plan.frames: (T + 1, 64, 64, 3) uint8
    plan = load_video_plan("wan.mp4", horizon=25)           # a generated video, cropped and aligned
"""

from gvpwm_ros.video.align import crop_from_aspect, pad_to_aspect, stride_for, temporal_align
from gvpwm_ros.video.blur import motion_blur
from gvpwm_ros.video.io import export_generator_inputs, export_plan, load_video_plan, read_video, video_info, \
    write_video
from gvpwm_ros.video.sources import SOURCES, VideoPlan, make_video_plan

__all__ = ["SOURCES", "VideoPlan", "crop_from_aspect", "export_generator_inputs", "export_plan", "load_video_plan",
           "make_video_plan", "motion_blur", "pad_to_aspect", "read_video", "stride_for", "temporal_align",
           "video_info", "write_video"]

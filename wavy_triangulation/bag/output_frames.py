"""A frame's outputs into an output bag, as the node publishes them: one writer for ``replay`` and
``replay-batch`` (the bytes are ``outputs.encoders``', under the bag names of ``outputs.topics``)."""
from __future__ import annotations

from ..outputs.encoders import DiagnosticLevel, OutputEncoder, diagnostics, distortion_diagnostics
from ..outputs.topics import DIAGNOSTICS
from ..pipeline import FrameEstimates
from ..settings.settings import Settings
from .writer import BagWriter


def output_encoder(settings: Settings) -> OutputEncoder:
    """The encoder of the outputs of ``settings``: in ``Settings.frame_id``, the rig pose in the world frame."""
    return OutputEncoder(frame_id=settings.frame_id, box_color_scale_m=settings.outputs.box_color_scale,
                         world_frame_id=settings.pose.world_frame_id if settings.pose is not None else None)


def write_frame(out: BagWriter, est: FrameEstimates, encoder: OutputEncoder, cameras: list[str]) -> None:
    """A frame's outputs into the bag: the bytes the node publishes, under the topics' bag names (and the
    distortion statistics in use, ``cameras`` the views' names)."""
    stamp = est.stamp_ns
    for topic, data in encoder.frame(est).items():
        out.write_serialized(topic.bag_name, stamp, topic.msgtype, data)
    out.write_serialized(DIAGNOSTICS.bag_name, stamp, DIAGNOSTICS.msgtype, diagnostics(
        stamp_ns=stamp, level=DiagnosticLevel.WARN if est.problems else DiagnosticLevel.OK,
        name='wavy_triangulation: pipeline', message='; '.join(est.problems) or 'ok',
        hardware_id='wavy_triangulation',
        values={'tracks_alive': est.tracks_alive, 'points_published': len(est), **est.landmarks.as_values(),
                **{f'{k}_ms': f'{v:.2f}' for k, v in est.timings_ms.items()}}))
    if est.distortion is not None:
        out.write_serialized(DIAGNOSTICS.bag_name, stamp, DIAGNOSTICS.msgtype, distortion_diagnostics(
            est.distortion, stamp_ns=stamp, cameras=cameras))

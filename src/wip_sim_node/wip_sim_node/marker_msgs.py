"""The robot as visualization_msgs messages (the plant's wip/markers), from markers' geometry.

Packing only: the geometry is wip_sim_node.markers' (ROS-free, tested alone).
"""
from __future__ import annotations

import math

from geometry_msgs.msg import Point, TransformStamped
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from wip_ros import contract
from wip_ros import convert

from .markers import SURFACE_POINTS, WHEEL_WIDTH


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=r, g=g, b=b, a=a)


class RobotMarkers:
    """The robot as a visualization_msgs/MarkerArray, from a markers.RobotGeometry.

    Namespace "wip", frame "world" (contract.MARKER_FRAME, REP 103: x forward, z up, the wheel
    axle along y), action ADD, lifetime 0 (until replaced), frame_locked false; the same six
    ids every time, so each array replaces the last:

    0 wheel: CYLINDER at the wheel centre, its axis along y (rotated 90 deg about x),
      diameter 2 r, width markers.WHEEL_WIDTH r;
    1 rod: LINE_LIST from the centre to the bob (length l);
    2 bob: SPHERE at the pendulum's tip;
    3 surface: LINE_STRIP, the contact path SURFACE_HALF_SPAN l either side of the wheel;
    4 spoke: LINE_LIST from the centre to the rim point that was on top at beta = 0 (shows
      beta), on the wheel's -y face;
    5 label: TEXT_VIEW_FACING above the bob: t, u, beta' and the contact mode.

    wheel_frame() is the matching geometry_msgs/TransformStamped world -> wip_wheel (the
    wheel centre, world axes), for a 3D view to follow. The messages are refilled in place
    (publish serializes at once).
    """

    NS = "wip"
    WHEEL, ROD, BOB, SURFACE, SPOKE, LABEL = range(6)

    def __init__(self, r: float, rod: float):
        self.r, self.rod = r, rod
        w = WHEEL_WIDTH * r
        self.face_y = -(0.5 * w + 0.01 * r)
        spec = ((Marker.CYLINDER, (2 * r, 2 * r, w), _rgba(0.25, 0.25, 0.28)),
                (Marker.LINE_LIST, (0.03 * rod, 0.0, 0.0), _rgba(0.65, 0.65, 0.7)),
                (Marker.SPHERE, (0.16 * rod,) * 3, _rgba(0.85, 0.2, 0.15)),
                (Marker.LINE_STRIP, (0.08 * r, 0.0, 0.0), _rgba(0.55, 0.4, 0.25)),
                (Marker.LINE_LIST, (0.08 * r, 0.0, 0.0), _rgba(1.0, 0.75, 0.1)),
                (Marker.TEXT_VIEW_FACING, (0.0, 0.0, 0.1 * rod), _rgba(0.1, 0.45, 0.9)))
        self.msg = MarkerArray()
        for i, (kind, scale, color) in enumerate(spec):
            m = Marker()
            m.header.frame_id = contract.MARKER_FRAME
            m.ns, m.id, m.type, m.action = self.NS, i, kind, Marker.ADD
            m.scale.x, m.scale.y, m.scale.z = scale
            m.color = color
            m.frame_locked = False
            m.pose.orientation.w = 1.0
            self.msg.markers.append(m)
        # The cylinder's axis (its z) along the axle: 90 deg about x.
        q = self.msg.markers[self.WHEEL].pose.orientation
        q.x = q.w = math.sqrt(0.5)
        self.msg.markers[self.ROD].points = [Point(), Point()]
        self.msg.markers[self.SPOKE].points = [Point(), Point()]
        self.msg.markers[self.SURFACE].points = [Point() for _ in range(SURFACE_POINTS)]
        self.frame = TransformStamped()
        self.frame.header.frame_id = contract.MARKER_FRAME
        self.frame.child_frame_id = contract.WHEEL_FRAME
        self.frame.transform.rotation.w = 1.0

    def array(self, g, t_s: float) -> MarkerArray:
        st = convert.stamp(t_s)
        mk = self.msg.markers
        for m in mk:
            m.header.stamp = st
        (cx, cz), (tx, tz), (sx, sz) = g.centre, g.tip, g.spoke
        p = mk[self.WHEEL].pose.position
        p.x, p.z = cx, cz
        a, b = mk[self.ROD].points
        a.x, a.z, b.x, b.z = cx, cz, tx, tz
        p = mk[self.BOB].pose.position
        p.x, p.z = tx, tz
        for pt, (x, z) in zip(mk[self.SURFACE].points, g.surface):
            pt.x, pt.z = x, z
        a, b = mk[self.SPOKE].points
        a.x, a.z, b.x, b.z = cx, cz, sx, sz
        a.y = b.y = self.face_y
        p = mk[self.LABEL].pose.position
        p.x, p.z = tx, tz + 0.3 * self.rod
        contact = {0: "stuck", 1: "rolling +", -1: "rolling -"}.get(g.contact, str(g.contact))
        mk[self.LABEL].text = (f"t = {g.t:.1f} ({g.t_s:.2f} s)\nu = {g.u:+.5f}\n"
                               f"beta' = {g.beta_dot:+.5f} {contact}")
        return self.msg

    def wheel_frame(self, g, t_s: float) -> TransformStamped:
        f = self.frame
        f.header.stamp = convert.stamp(t_s)
        f.transform.translation.x, f.transform.translation.z = g.centre
        return f

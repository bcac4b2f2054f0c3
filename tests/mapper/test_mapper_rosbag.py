"""Write a tiny ROS 2 bag with rosbags' own writer and read it back through the loader."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

from mapper import DatasetError
from mapper._geometry import tq_from_pose
from mapper.datasets import RosbagDataset, RosbagTopics, SyntheticDataset

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types


def _header(t: float, frame: str) -> Any:
    sec = int(t)
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9)), frame_id=frame
    )


def _image(t: float, arr: np.ndarray, enc: str) -> Any:
    h, w = arr.shape[:2]
    data = np.ascontiguousarray(arr).view(np.uint8).reshape(-1)
    return T["sensor_msgs/msg/Image"](
        header=_header(t, "cam"),
        height=h,
        width=w,
        encoding=enc,
        is_bigendian=0,
        step=data.size // h,
        data=data,
    )


def _tf(t: float, parent: str, child: str, M: np.ndarray) -> Any:
    tt, q = tq_from_pose(M)
    return T["geometry_msgs/msg/TransformStamped"](
        header=_header(t, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=tt[0], y=tt[1], z=tt[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )


def _write_bag(path: Path, ds: SyntheticDataset, n: int, compressed: bool) -> None:
    K = ds.intrinsics
    # camera mounted on the base: T_base_cam fixed; tf carries map->base_link, tf_static base_link->cam
    T_base_cam = np.eye(4)
    T_base_cam[:3, 3] = [0.1, 0.0, 0.3]
    with Writer(path, version=9) as w:
        ccolor = w.add_connection(
            "/camera/color/image_raw" + ("/compressed" if compressed else ""),
            "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image",
            typestore=TS,
        )
        cdepth = w.add_connection("/camera/depth/image_rect_raw", "sensor_msgs/msg/Image", typestore=TS)
        cinfo = w.add_connection("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", typestore=TS)
        ctf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=TS)
        cstatic = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=TS)
        codom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=TS)
        cimu = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=TS)

        def put(conn: Any, t: float, msg: Any, typ: str) -> None:
            w.write(conn, int(t * 1e9), TS.serialize_cdr(msg, typ))

        t0 = 100.0
        static = T["tf2_msgs/msg/TFMessage"](transforms=[_tf(t0, "base_link", "cam", T_base_cam)])
        put(cstatic, t0, static, "tf2_msgs/msg/TFMessage")
        for i in range(n):
            f = ds[i]
            t = t0 + f.timestamp
            assert f.T_world_cam is not None
            T_map_base = f.T_world_cam @ np.linalg.inv(T_base_cam)
            if compressed:
                ok, buf = cv2.imencode(".png", f.color[:, :, ::-1])
                assert ok
                cmsg = T["sensor_msgs/msg/CompressedImage"](
                    header=_header(t, "cam"), format="png", data=buf.reshape(-1)
                )
                put(ccolor, t, cmsg, "sensor_msgs/msg/CompressedImage")
            else:
                put(ccolor, t, _image(t, f.color, "rgb8"), "sensor_msgs/msg/Image")
            mm = np.round(f.depth * 1000).astype(np.uint16)
            put(cdepth, t + 0.003, _image(t + 0.003, mm, "16UC1"), "sensor_msgs/msg/Image")
            info = T["sensor_msgs/msg/CameraInfo"](
                header=_header(t, "cam"),
                height=K.height,
                width=K.width,
                distortion_model="plumb_bob",
                d=np.zeros(5),
                k=K.matrix().reshape(-1),
                r=np.eye(3).reshape(-1),
                p=np.zeros(12),
                binning_x=0,
                binning_y=0,
                roi=T["sensor_msgs/msg/RegionOfInterest"](
                    x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
                ),
            )
            put(cinfo, t, info, "sensor_msgs/msg/CameraInfo")
            put(
                ctf,
                t,
                T["tf2_msgs/msg/TFMessage"](transforms=[_tf(t, "map", "base_link", T_map_base)]),
                "tf2_msgs/msg/TFMessage",
            )
            tt, q = tq_from_pose(T_map_base)
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=tt[0], y=tt[1], z=tt[2]),
                orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            )
            odom = T["nav_msgs/msg/Odometry"](
                header=_header(t, "odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    ),
                    covariance=np.zeros(36),
                ),
            )
            put(codom, t, odom, "nav_msgs/msg/Odometry")
            v3 = T["geometry_msgs/msg/Vector3"]
            imu = T["sensor_msgs/msg/Imu"](
                header=_header(t, "imu"),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9),
                angular_velocity=v3(x=0.0, y=0.0, z=0.5 * i),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=v3(x=0.0, y=0.0, z=9.8),
                linear_acceleration_covariance=np.zeros(9),
            )
            put(cimu, t, imu, "sensor_msgs/msg/Imu")
    np.save(path.parent / "T_base_cam.npy", T_base_cam)


@pytest.mark.parametrize("compressed", [False, True])
def test_ros2_bag_roundtrip(tmp_path: Path, tiny_synthetic: SyntheticDataset, compressed: bool) -> None:
    bag = tmp_path / "bag"
    _write_bag(bag, tiny_synthetic, 5, compressed)
    ds = RosbagDataset(bag, RosbagTopics(camera_frame="cam", world_frame="map"))
    assert len(ds) == 5
    assert ds.intrinsics == tiny_synthetic.intrinsics
    for i in range(5):
        f, g = tiny_synthetic[i], ds[i]
        np.testing.assert_array_equal(g.color, f.color)
        np.testing.assert_allclose(g.depth, f.depth, atol=6e-4)
        assert g.T_world_cam is not None and f.T_world_cam is not None
        np.testing.assert_allclose(g.T_world_cam, f.T_world_cam, atol=1e-6)
        assert g.gyro is not None and g.gyro[2] == pytest.approx(0.5 * i)
    # no tf chain for this camera frame: odometry composed with the configured extrinsic
    Tbc = np.load(tmp_path / "T_base_cam.npy")
    ds2 = RosbagDataset(bag, RosbagTopics(camera_frame="nope", T_base_cam=tuple(map(tuple, Tbc))))
    g = ds2[2]
    ft = tiny_synthetic[2].T_world_cam
    assert g.T_world_cam is not None and ft is not None
    np.testing.assert_allclose(g.T_world_cam, ft, atol=1e-6)


def test_bag_without_images_is_a_dataset_error(tmp_path: Path) -> None:
    bag = tmp_path / "empty"
    with Writer(bag, version=9) as w:
        c = w.add_connection("/odom_only", "std_msgs/msg/String", typestore=TS)
        w.write(c, 1, TS.serialize_cdr(T["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    with pytest.raises(DatasetError, match="topics"):
        RosbagDataset(bag)

"""open3d must import on a fresh machine without the system libusb (CI proves it)."""


def test_open3d_imports_and_raycasts():
    import numpy as np

    from rugslam._open3d import o3d

    scene = o3d.t.geometry.RaycastingScene()
    box = o3d.t.geometry.TriangleMesh.from_legacy(o3d.geometry.TriangleMesh.create_box())
    scene.add_triangles(box)
    rays = o3d.core.Tensor(np.array([[0.5, 0.5, 5.0, 0.0, 0.0, -1.0]], dtype=np.float32))
    t_hit = scene.cast_rays(rays)["t_hit"].numpy()
    assert abs(float(t_hit[0]) - 4.0) < 1e-5  # box top face is at z = 1

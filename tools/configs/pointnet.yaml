detection: {classifier: pointnet}

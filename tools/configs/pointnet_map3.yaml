detection: {classifier: pointnet}
mapping: {detection_min_score: 0.3}

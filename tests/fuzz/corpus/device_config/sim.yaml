scene: ../data/scenes/default.yaml

"""One task id per appendix-F experiment (table), for the preset tests of tests/algorithms (imported by name: pytest
puts this folder on sys.path)."""

TASK_OF = {
    "reacher5d": "mp3rl/Reacher5dSparse-v0",
    "box_pushing": "mp3rl/BoxPushingDense-v0",
    "metaworld": "mp3rl/MetaWorld-reach-v3",
    "hopper_jump": "mp3rl/HopperJump-v0",
    "beer_pong": "mp3rl/BeerPong-v0",
    "table_tennis": "mp3rl/TableTennis-v0",
    "test": "mp3rl/PointReach-v0",
}

# expect-field: (file)
name: badname
tasks: [mp3rl/PlatformTestLine-v0]

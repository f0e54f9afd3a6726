"""mp3rl.algorithms: policies, critics, trust-region projections, MP3 / MP3-BB and the paper's baselines.

Pure torch / numpy: nothing here imports Ray or MLflow.

Modules:
    base            the interface every method implements (Algorithm, Policy, Transitions, SampleKind)
    registry        names, presets per task table, env kwargs, construction (the platform's entry point)
    config          typed, validated config dataclasses (field <-> table row mapping in its docstring)
    presets         appendix F tables 1-6, every column, plus CI-sized presets for the test tasks
    networks        Gaussian MLP policy (diag / full Cholesky, contextual or not), value and Q networks
    normalization   running observation / reward normalisation with clipping
    gae             GAE over decisions of their own length (steps, segments, episodes), minibatches
    onpolicy        the shared update loop of PPO, TRPL, MP3, MP3-BB, MP3-PPO, MP3-BB-PPO, NDP
    ppo, trpl, mp3, mp3_ppo, sac, ndp, es, cmore    one file per method
    projections     trust-region projection layers (KL, W2, Frobenius)
    sampling        the one sampler: RolloutWorker (sampling, evaluation, action clipping, seeding), Ray-free
    loop            the single-process training loop on that worker (tests, examples, peer)
"""

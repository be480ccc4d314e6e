hydra:
  run:
    dir: /work/main/results/rank_study/runs/laber_minatar/oracle_rank_s4
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${replay.name}_s${seed}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: impper-train
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'replay=base is the fields the replay schemes share, not a scheme. Continue
      a stopped run with

      impper-train hydra.run.dir=<run folder> resume=true (docs/training.md). Powered
      by Hydra

      (https://hydra.cc); use --hydra-help to view Hydra specific help.'
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: RUN
  searchpath: []
  callbacks: {}
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.run.dir=/work/main/results/rank_study/runs/laber_minatar/oracle_rank_s4
    - hydra.mode=RUN
    task:
    - experiment=minatar_small
    - env=minatar_breakout
    - replay=oracle_rank
    - seed=4
    - eval.stop_return=null
    - checkpoint.every_frames=0
    - progress=false
  job:
    name: train
    chdir: false
    override_dirname: checkpoint.every_frames=0,env=minatar_breakout,eval.stop_return=null,experiment=minatar_small,progress=false,replay=oracle_rank,seed=4
    id: ???
    num: ???
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /root/laber_wt
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /root/laber_wt/configs
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /work/main/results/rank_study/runs/laber_minatar/oracle_rank_s4
    choices:
      debug: null
      experiment: minatar_small
      replay: oracle_rank
      env: minatar_breakout
      algo: dqn
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: basic
      hydra/output: default
  verbose: false

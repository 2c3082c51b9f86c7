# Hydra's job logging without its file handler: log lines go to the console only.
# runners.train writes <run dir>/train.log itself, once the folder is accepted, so a
# refused or rejected run writes nothing into its folder (and a read-only finished run
# can still be skipped).
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
root:
  level: INFO
  handlers: [console]

disable_existing_loggers: false

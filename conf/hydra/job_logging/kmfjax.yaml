# @package hydra.job_logging
# kmfjax's messages at INFO (hydra.verbose=kmfjax for DEBUG: per-cell lines);
# other libraries (JAX backend probing, MJX) only from WARNING.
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
    # kmfjax.app.store.run_log: opened when the run starts, so a refused command leaves the run directory as it was
    class: kmfjax.app.store.run_log.RunFileHandler
    formatter: simple
    filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
root:
  level: WARNING
  handlers: [console, file]
loggers:
  kmfjax:
    level: INFO
disable_existing_loggers: false

# Log each run (and each sweep, as a parent run with one child per job) to MLflow: params, step
# metrics, tags, plots and the last policy. `imitcli train tracking=mlflow`; needs the track extra.
# uri null: sqlite:///<runs folder>/mlflow.db (runs/mlflow.db for the default folders);
# e.g. tracking.uri=http://mlflow.example.org:5000 for a shared server.
kind: mlflow
uri: null
experiment: imitcli

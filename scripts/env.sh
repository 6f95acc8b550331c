# Environment every SEIL process runs with (sourced by main.sh and test.sh).
export MUJOCO_GL="${MUJOCO_GL:-egl}"          # headless rendering
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-$MUJOCO_GL}"
export PREFECT_HOME="${PREFECT_HOME:-$PWD/artifacts/.prefect}"
export PREFECT_SERVER_ANALYTICS_ENABLED=false
# The temporary local API starts a server subprocess; on a loaded 2-core machine that can take
# well over Prefect's default 20 s (seen: 120 s while four simulations ran).
export PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS="${PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS:-600}"
mkdir -p "$PREFECT_HOME"
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1

# Environment every SEIL process runs with (sourced by main.sh and test.sh).
export MUJOCO_GL="${MUJOCO_GL:-egl}"          # headless rendering
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-$MUJOCO_GL}"
export PREFECT_HOME="${PREFECT_HOME:-$PWD/artifacts/.prefect}"
export PREFECT_SERVER_ANALYTICS_ENABLED=false
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1

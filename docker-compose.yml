# gaitforge services, one image (Dockerfile). Settings come from the environment (or a .env
# file next to this one), never from edits here:
#
#   GAITFORGE_WORKERS=4 docker-compose up --scale worker=4 trainer     # train with 4 robots
#   GAITFORGE_CONFIG=configs/ppo.toml GAITFORGE_WORKERS=4 docker-compose up --scale worker=4 trainer
#   docker-compose up server                                           # a server for your own agents
#   docker-compose up server viewer                                    # + the browser viewer on it:
#                                                                      #   http://127.0.0.1:8080/
#
#   GAITFORGE_CONFIG        run config for the trainer (default configs/cmaes.toml)
#   GAITFORGE_WORKERS       robots = worker replicas; must equal --scale worker=N (default 2)
#   GAITFORGE_TRAIN_ARGS    more trainer arguments, e.g. "--set train.budget=60"
#   GAITFORGE_RUN           run folder name under ./runs (default compose)
#   GAITFORGE_AGENT_PORT / GAITFORGE_MONITOR_PORT   host ports of the server service (3100 / 3200)
#   GAITFORGE_VIEWER_PORT   host port of the viewer service (8080), published on 127.0.0.1 only
#
# Only the server and viewer services publish ports to the host. Workers and trainer talk over the
# compose network: each worker runs a private simulation server inside its container (one
# server per robot, see scripts/worker_stack.py) and serves the control protocol on port 5600;
# the trainer finds every replica through the service name (dns+tcp://worker:5600).

x-gaitforge: &gaitforge
  build: .
  image: gaitforge:latest
  init: true

services:
  server:
    <<: *gaitforge
    command: ["python", "-m", "server", "--host", "0.0.0.0", "--agent-port", "3100", "--monitor-port", "3200"]
    environment:
      GAITFORGE_SERVER_SYNC: "${GAITFORGE_SERVER_SYNC:-0}"
      GAITFORGE_SERVER_REAL_TIME: "${GAITFORGE_SERVER_REAL_TIME:-1}"
      GAITFORGE_SERVER_GROUND_TRUTH: "${GAITFORGE_SERVER_GROUND_TRUTH:-0}"
    ports:
      - "${GAITFORGE_AGENT_PORT:-3100}:3100"
      - "${GAITFORGE_MONITOR_PORT:-3200}:3200"

  viewer:
    <<: *gaitforge
    depends_on:
      - server
    # Binds every address inside its container; the host publishes it on loopback only
    # (another machine: ssh -L 8080:127.0.0.1:8080 HOST). It reconnects while the server starts.
    command: ["python", "-m", "viewer", "--server", "server:3200", "--bind", "0.0.0.0", "--http-port", "8080"]
    ports:
      - "127.0.0.1:${GAITFORGE_VIEWER_PORT:-8080}:8080"

  worker:
    <<: *gaitforge
    command: ["python", "scripts/worker_stack.py", "--control", "tcp://0.0.0.0:5600"]
    environment:
      GAITFORGE_ROBOT_TYPE: "${GAITFORGE_ROBOT_TYPE:-0}"
    expose:
      - "5600"

  trainer:
    <<: *gaitforge
    depends_on:
      - worker
    command: >-
      sh -c 'sleep 5 && exec python -m experiments.train
      --config "${GAITFORGE_CONFIG:-configs/cmaes.toml}"
      --out "runs/${GAITFORGE_RUN:-compose}"
      --set env.robots=${GAITFORGE_WORKERS:-2}
      --set "env.workers=[\"dns+tcp://worker:5600\"]"
      --resume --no-progress ${GAITFORGE_TRAIN_ARGS:-}'
    volumes:
      - ./runs:/opt/gaitforge/runs

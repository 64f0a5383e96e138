# One image for every gaitforge service (server, agent workers, trainer); see docker-compose.yml.
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    # torch's CPU build (the PyPI default pulls the CUDA one, gigabytes the simulator never uses)
    PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu
WORKDIR /opt/gaitforge
COPY pyproject.toml README.md ./
COPY server server
COPY agent_client agent_client
COPY walk_engine walk_engine
COPY gym_bridge gym_bridge
COPY control_protocol control_protocol
COPY algorithms algorithms
COPY simwire simwire
COPY configs configs
COPY scripts scripts
RUN pip install -e .
# 3100 agents, 3200 monitor/trainer (server); 5600 control (agent worker)
EXPOSE 3100 3200 5600
CMD ["python", "-m", "server", "--host", "0.0.0.0"]

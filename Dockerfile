# One image for every gaitforge service (server, agent workers, trainer).
FROM python:3.11-slim
WORKDIR /opt/gaitforge
COPY . .
RUN pip install --no-cache-dir -e .
EXPOSE 3100 3200
CMD ["python", "-m", "server", "--host", "0.0.0.0"]

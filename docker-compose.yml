# gaitforge services. Filled in by the end-to-end issue; for now only the physics server.
services:
  server:
    build: .
    command: ["python", "-m", "server", "--host", "0.0.0.0", "--sync", "--no-real-time"]
    ports:
      - "3100:3100"
      - "3200:3200"

# Two VLV server replicas sharing their sessions in one Redis.
#
#   docker compose -f docker/compose.yaml up --build       # from the repository root
#   curl -s localhost:8000/readyz; curl -s localhost:8001/readyz
#
# A robot may send each request of a session to either replica. The servers are published on
# 127.0.0.1 only; VLV_BIND=0.0.0.0 in the shell running compose publishes them on every
# interface, and then set VLV_API_KEYS too. Redis is reachable only on the compose network (no
# published port). docker/README.md says how to set keys and the address.
name: vlv

x-vlv-server: &vlv-server
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: vlv-nav:latest
  environment:
    VLV_SESSION_STORE: redis://redis:6379/0
    VLV_LOG_FORMAT: json
    # No value: taken from the shell running compose, and left unset when the shell has none.
    VLV_API_KEYS:
  depends_on:
    redis:
      condition: service_healthy
  restart: unless-stopped
  # The server gives in-flight requests up to 10 s after SIGTERM; docker's default is 10 s too.
  stop_grace_period: 20s

services:
  redis:
    image: redis:7-alpine
    # Sessions expire on their own TTL; no persistence needed for this deployment.
    command: ["redis-server", "--save", "", "--appendonly", "no"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 5s
    restart: unless-stopped

  # Host address: 127.0.0.1 unless VLV_BIND says otherwise (0.0.0.0: every interface).
  vlv-a:
    <<: *vlv-server
    ports:
      - "${VLV_BIND:-127.0.0.1}:8000:8000"

  vlv-b:
    <<: *vlv-server
    ports:
      - "${VLV_BIND:-127.0.0.1}:8001:8000"

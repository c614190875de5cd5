# The shared queue on one Docker host: PostgreSQL, the daemon (no local workers) and workers
# that can be scaled. docs/DEPLOY.md explains each part. From the repository's root:
#
# 1. The database password, in docker/.env (compose reads .env beside this file; keep it out
#    of git, mode 0600):
#        printf 'TAPLAB_PG_PASSWORD=%s\n' "$(head -c 24 /dev/urandom | base64 | tr -d '/+=')" > docker/.env
#        chmod 600 docker/.env
#
# 2. The token file, before the first `up` (the daemon refuses to start without it). It lives
#    in a directory mounted at /etc/taplab: mount the directory, not the file, because
#    `taplab token add` replaces the file (write and rename), and a container that bind-mounts
#    the file itself would keep seeing the old one. Each command prints a token once; hand it to
#    its user, who sets TAPLAB_TOKEN:
#        mkdir -p docker/secrets
#        docker compose -f docker/compose.yaml build daemon        # tags the image taplab:latest
#        docker run --rm --user "$(id -u):$(id -g)" -v "$PWD/docker/secrets:/etc/taplab" \
#            taplab:latest token add alice --admin --file /etc/taplab/tokens.json
#    (or, with a build on the host: ./build/taplab token add alice --admin --file docker/secrets/tokens.json)
#    The file holds only SHA-256 hashes; it must be readable by uid 10001 (the image's taplab
#    user): `chmod 644 docker/secrets/tokens.json`, `chmod 755 docker/secrets`.
#
# 3. Start, with as many workers as the host has cores for:
#        docker compose -f docker/compose.yaml up -d --scale worker=4
#        TAPLAB_SERVER=http://127.0.0.1:8080 TAPLAB_TOKEN=... ./build/taplab status
#    After editing the token file (a revoked user's entry deleted), make the daemon re-read it:
#        docker compose -f docker/compose.yaml kill -s SIGHUP daemon
#
# Workers on other hosts reach the same PostgreSQL: publish its port (commented below) only on a
# network you trust, and see docs/DEPLOY.md for pg_hba.conf and TLS.

name: taplab

x-taplab-image: &taplab-image
  image: taplab:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile

x-store-environment: &store-environment
  # libpq reads the password from PGPASSWORD, so it is in neither the URL nor the command line.
  PGPASSWORD: ${TAPLAB_PG_PASSWORD:?set TAPLAB_PG_PASSWORD in docker/.env (see the top of compose.yaml)}

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: taplab
      POSTGRES_DB: taplab
      POSTGRES_PASSWORD: ${TAPLAB_PG_PASSWORD:?set TAPLAB_PG_PASSWORD in docker/.env (see the top of compose.yaml)}
    volumes:
      - pgdata:/var/lib/postgresql/data
    # ports:
    #   - "5432:5432"   # only for workers on other hosts, on a trusted network
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U taplab -d taplab -h 127.0.0.1"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 10s
    restart: unless-stopped

  daemon:
    <<: *taplab-image
    command:
      - serve
      - --store
      - postgresql://taplab@postgres:5432/taplab
      - --workers
      - "0"
      - --bind
      - 0.0.0.0
      - --port
      - "8080"
      - --auth
      - /etc/taplab/tokens.json
    environment: *store-environment
    volumes:
      - ./secrets:/etc/taplab:ro
    ports:
      # Loopback only: put the TLS proxy of docs/DEPLOY.md in front for the lab's network.
      - "127.0.0.1:8080:8080"
    depends_on:
      postgres:
        condition: service_healthy
    # The image's HEALTHCHECK (taplab health) applies.
    init: true
    restart: unless-stopped

  worker:
    <<: *taplab-image
    # No container_name and no ports, so `--scale worker=N` can start N of them. Each runs one
    # task (one realization) at a time on TAPLAB_WORKER_THREADS threads.
    command:
      - worker
      - --store
      - postgresql://taplab@postgres:5432/taplab
      - --workers
      - "1"
      - --threads
      - ${TAPLAB_WORKER_THREADS:-1}
    environment: *store-environment
    depends_on:
      postgres:
        condition: service_healthy
      daemon:
        condition: service_healthy
    # A worker serves no HTTP: the image's HEALTHCHECK is for the daemon.
    healthcheck:
      disable: true
    init: true
    # On `docker compose stop` a worker gets SIGTERM: it finishes the tap it is in (minutes for
    # the paper's 1600 grains), checkpoints it and hands the task back; SIGKILL after this long.
    # A task it could not hand back is claimed again by another worker once its lease runs
    # out, and resumes from its last checkpoint.
    stop_grace_period: 10m
    restart: unless-stopped

volumes:
  pgdata:

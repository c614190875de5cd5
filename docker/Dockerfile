# syntax=docker/dockerfile:1
# taplab's image. From the repository's root:
#
#   docker build -f docker/Dockerfile -t taplab .
#
# The build stage runs the README's own scripts and nothing else, so the image holds the build
# that CI (.ci/run -> scripts/test.sh -> scripts/build.sh) builds and tests:
# tests/docker/check_dockerfile.sh fails if a RUN of the build stage is anything but
# `bash scripts/setup.sh`, `bash scripts/build.sh` or `bash scripts/bundle.sh DIR`.
# docker/Dockerfile.dockerignore keeps build/ and the work directories out of the context (a
# host's build/ would bring a CMakeCache.txt made for another source path).
#
# The runtime stage holds the binary and the shared libraries it loads (scripts/bundle.sh), a
# user, /data and /etc/taplab. Its default command is the daemon on the SQLite store in the /data
# volume, listening on all addresses, so it needs the token file /etc/taplab/tokens.json (mount
# a directory there; docs/DEPLOY.md and docker/compose.yaml say how to make the file).

FROM debian:12 AS build
WORKDIR /src
# The Debian packages in a layer of their own: a change to the sources does not reinstall them.
COPY scripts/setup.sh scripts/setup.sh
RUN bash scripts/setup.sh
COPY . .
# build.sh runs setup.sh again (it finds every package present) and builds build/ in Release.
RUN bash scripts/build.sh
RUN bash scripts/bundle.sh /bundle

FROM debian:12 AS runtime
# A fixed uid/gid, so files on a bind mount (the token file) can be given to it from the host.
RUN groupadd --system --gid 10001 taplab \
 && useradd --system --uid 10001 --gid taplab --home-dir /data --no-create-home --shell /usr/sbin/nologin taplab \
 && mkdir -p /data /etc/taplab \
 && chown taplab:taplab /data
# The bundle: /opt/taplab/bin/taplab and /opt/taplab/lib/*.so.* (glibc is the base image's).
COPY --from=build /bundle/ /opt/taplab/
ENV PATH=/opt/taplab/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    LD_LIBRARY_PATH=/opt/taplab/lib
USER taplab
WORKDIR /data
VOLUME /data
EXPOSE 8080
# GET /v1/health needs no token; `taplab health` exits 0 when it answers 200. A worker container
# serves no HTTP: compose.yaml turns this check off for it.
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
  CMD ["taplab", "health", "--server", "http://127.0.0.1:8080"]
ENTRYPOINT ["taplab"]
CMD ["serve", "--store", "/data/taplab.db", "--bind", "0.0.0.0", "--port", "8080", "--auth", "/etc/taplab/tokens.json"]

#!/usr/bin/env bash
# Checks that docker/Dockerfile builds taplab with the README's own scripts and nothing else, so
# that what CI tests (.ci/run -> scripts/test.sh -> scripts/build.sh) is what the image holds.
# No Docker engine is needed: the file is parsed here.
#
# usage: bash tests/docker/check_dockerfile.sh [DOCKERFILE]    (docker/Dockerfile by default)
#        bash tests/docker/check_dockerfile.sh --self-test      (broken copies must be refused)
#
# What it checks:
#   - every FROM is Debian 12 (debian:12, debian:bookworm, their -slim and 12.N tags, a digest
#     allowed); at least two stages; no ARG (a FROM or a script must not depend on one);
#   - the build stages (all but the last) hold only FROM, WORKDIR, COPY, RUN and LABEL (no ENV,
#     ARG, ADD, SHELL or USER that would change what the scripts do), COPY only from the context
#     or an earlier stage, and every RUN is exactly one of
#         bash scripts/setup.sh | bash scripts/build.sh | bash scripts/bundle.sh /ABSOLUTE/DIR
#     (shell form, no RUN flags, no heredoc); setup.sh, build.sh and bundle.sh each run, the whole
#     repository is copied (COPY . ...) before build.sh runs, bundle.sh runs after build.sh;
#   - the runtime stage (the last) has no ADD, ARG, SHELL or ONBUILD; its RUNs are only user and
#     directory creation (groupadd, useradd, mkdir, chown, chmod joined by &&, nothing else of
#     the shell); its COPYs only copy the bundle directory from an earlier stage; its last USER
#     is not root; VOLUME /data; EXPOSE 8080; a HEALTHCHECK that runs `taplab health`; the
#     default command serves --store /data/taplab.db;
#   - a .dockerignore for the Dockerfile (docker/Dockerfile.dockerignore, or .dockerignore at the
#     root) leaves build/ out of the context.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"

problems=()
problem() { problems+=("$*"); }

# Words of an instruction's arguments, whether shell form or a JSON list: ["a", "b"] -> a b.
words_of() {
  local s="$1"
  if [[ "$s" =~ ^[[:space:]]*\[ ]]; then
    s="${s#*[}"
    s="${s%]*}"
    s="$(sed -e 's/"[[:space:]]*,[[:space:]]*"/ /g' -e 's/^[[:space:]]*"//' -e 's/"[[:space:]]*$//' <<<"$s")"
  fi
  squash "$s"
}

# Whitespace runs made one space, none at either end.
squash() {
  printf '%s' "$1" | tr -s '[:space:]' ' ' | sed -e 's/^ //' -e 's/ $//'
}

is_debian12() {
  [[ "$1" =~ ^(docker\.io/)?(library/)?debian:(12|12\.[0-9]+|bookworm)(-slim)?(-[0-9]{8})?(@sha256:[0-9a-f]{64})?$ ]]
}

check() {
  local file="$1"
  problems=()
  [ -f "$file" ] || { problem "$file does not exist"; return; }

  # Logical lines: comments dropped (also inside a continued instruction, as Docker does),
  # continuation lines (ending in a backslash) joined.
  local -a instr=() lines=()
  local line current="" lineno=0 startline=0
  if grep -qiE '^#[[:space:]]*escape[[:space:]]*=' "$file"; then
    problem "the escape parser directive is not supported by this check"
  fi
  while IFS= read -r line || [ -n "$line" ]; do
    lineno=$((lineno + 1))
    line="${line%$'\r'}"
    if [[ "$line" =~ ^[[:space:]]*# ]]; then continue; fi
    if [ -z "$current" ]; then
      [[ "$line" =~ ^[[:space:]]*$ ]] && continue
      startline=$lineno
    fi
    if [[ "$line" =~ ^(.*)\\[[:space:]]*$ ]]; then
      current+="${BASH_REMATCH[1]} "
      continue
    fi
    current+="$line"
    instr+=("$current")
    lines+=("$startline")
    current=""
  done <"$file"
  [ -z "$current" ] || problem "the file ends inside a continued instruction"

  # Stages.
  local -a stage_of=() stage_names=() stage_from_line=()
  local n_stages=0 k
  for k in "${!instr[@]}"; do
    local kw="${instr[$k]%%[[:space:]]*}"
    kw="${kw^^}"
    if [ "$kw" = FROM ]; then
      n_stages=$((n_stages + 1))
      stage_from_line+=("${lines[$k]}")
      local -a w
      read -r -a w <<<"${instr[$k]#*[[:space:]]}"
      local i=0
      while [ $i -lt ${#w[@]} ] && [[ "${w[$i]}" == --* ]]; do i=$((i + 1)); done
      local image="${w[$i]:-}" name=""
      if [ $((i + 2)) -lt ${#w[@]} ] || { [ $((i + 1)) -lt ${#w[@]} ] && [ "${w[$((i + 1))]^^}" = AS ]; }; then
        name="${w[$((i + 2))]:-}"
      fi
      stage_names+=("$name")
      is_debian12 "$image" || problem "line ${lines[$k]}: FROM $image: every stage must start from Debian 12 (debian:12 or debian:bookworm)"
    fi
    stage_of+=($((n_stages - 1)))
  done
  if [ "$n_stages" -lt 2 ]; then
    problem "need a multi-stage build: a build stage and a runtime stage ($n_stages FROM found)"
    return
  fi
  local last=$((n_stages - 1))

  local saw_setup=0 saw_build=0 saw_bundle=0 copied_repo=0 bundle_dir=""
  local user="" volume=0 expose=0 healthcheck=0 cmd="" entrypoint=""
  for k in "${!instr[@]}"; do
    local text="${instr[$k]}" at="line ${lines[$k]}"
    local kw="${text%%[[:space:]]*}"
    kw="${kw^^}"
    local args=""
    [[ "$text" == *[[:space:]]* ]] && args="$(sed -e 's/^[^[:space:]]*[[:space:]]*//' <<<"$text")"
    local st="${stage_of[$k]}"
    if [ "$st" -lt 0 ]; then
      problem "$at: $kw before the first FROM (no ARG: the images and the scripts must not depend on one)"
      continue
    fi
    if [ "$st" -lt "$last" ]; then
      # ---- a build stage
      case "$kw" in
        FROM | WORKDIR | LABEL) ;;
        COPY)
          local -a cw
          read -r -a cw <<<"$args"
          local c from="" srcs=()
          for c in "${cw[@]}"; do
            case "$c" in
              --from=*) from="${c#--from=}" ;;
              --*) ;;
              *) srcs+=("$c") ;;
            esac
          done
          if [ -n "$from" ]; then
            local ok=0 j
            for j in $(seq 0 $((st - 1))); do
              [ "$from" = "${stage_names[$j]}" ] || [ "$from" = "$j" ] && ok=1
            done
            [ $ok -eq 1 ] || problem "$at: COPY --from=$from: a build stage copies only the repository or an earlier stage"
          elif [ ${#srcs[@]} -ge 2 ]; then
            for c in "${srcs[@]:0:${#srcs[@]}-1}"; do
              [ "$c" = "." ] || [ "$c" = "./" ] && copied_repo=1
            done
          fi
          ;;
        RUN)
          local cmdline
          cmdline="$(words_of "$args")"
          if [[ "$args" =~ ^[[:space:]]*\[ ]]; then
            problem "$at: RUN $args: write the build stage's RUN in shell form (RUN bash scripts/...)"
          elif [[ "$args" == --* ]]; then
            problem "$at: RUN $args: no RUN flags in the build stage (--mount, --network, ... change what the scripts see)"
          elif [[ "$args" == *"<<"* ]]; then
            problem "$at: RUN with a heredoc: the build stage runs only the scripts"
          elif [ "$cmdline" = "bash scripts/setup.sh" ]; then
            saw_setup=1
          elif [ "$cmdline" = "bash scripts/build.sh" ]; then
            [ $copied_repo -eq 1 ] || problem "$at: bash scripts/build.sh runs before the whole repository is copied (COPY . ...)"
            saw_build=1
          elif [[ "$cmdline" =~ ^bash\ scripts/bundle\.sh\ (/[A-Za-z0-9._/-]+)$ ]]; then
            [ $saw_build -eq 1 ] || problem "$at: bash scripts/bundle.sh runs before bash scripts/build.sh"
            bundle_dir="${BASH_REMATCH[1]%/}"
            saw_bundle=1
          else
            problem "$at: RUN $cmdline: the build stage may only run 'bash scripts/setup.sh', 'bash scripts/build.sh' and 'bash scripts/bundle.sh /DIR' (whatever else it needs belongs in those scripts, so that CI runs it too)"
          fi
          ;;
        *)
          problem "$at: $kw in the build stage: only FROM, WORKDIR, COPY, RUN and LABEL (the environment must be the one the scripts get in CI)"
          ;;
      esac
    else
      # ---- the runtime stage
      case "$kw" in
        FROM | WORKDIR | LABEL | ENV | STOPSIGNAL) ;;
        ADD | ARG | SHELL | ONBUILD | MAINTAINER)
          problem "$at: $kw in the runtime stage: not allowed"
          ;;
        RUN)
          if [[ "$args" =~ ^[[:space:]]*\[ ]] || [[ "$args" == --* ]] || [[ "$args" == *"<<"* ]]; then
            problem "$at: RUN $args: the runtime stage's RUN must be plain shell-form user/directory creation"
          else
            local rest="${args//&&/$'\n'}"
            # shellcheck disable=SC2016  # the characters themselves, not an expansion
            if grep -q '[;|&<>`$(){}*?!\\]' <<<"$rest"; then
              problem "$at: RUN $args: only commands joined by &&, no other shell syntax, in the runtime stage"
            fi
            local seg
            while IFS= read -r seg; do
              seg="$(squash "$seg")"
              [ -n "$seg" ] || continue
              case "${seg%% *}" in
                groupadd | useradd | mkdir | chown | chmod) ;;
                *) problem "$at: RUN ... ${seg%% *} ...: the runtime stage may only create its user and directories (groupadd, useradd, mkdir, chown, chmod); it holds only the bundle" ;;
              esac
            done <<<"$rest"
          fi
          ;;
        COPY)
          local -a cw
          read -r -a cw <<<"$args"
          local c from="" srcs=()
          for c in "${cw[@]}"; do
            case "$c" in
              --from=*) from="${c#--from=}" ;;
              --chown=* | --chmod=* | --link) ;;
              --*) problem "$at: COPY $c: not allowed in the runtime stage" ;;
              *) srcs+=("$c") ;;
            esac
          done
          if [ -z "$from" ]; then
            problem "$at: COPY $args: the runtime stage copies nothing from the context, only the bundle from the build stage (COPY --from=build ${bundle_dir:-/bundle}/ ...)"
          else
            local ok=0 j
            for j in $(seq 0 $((last - 1))); do
              [ "$from" = "${stage_names[$j]}" ] || [ "$from" = "$j" ] && ok=1
            done
            [ $ok -eq 1 ] || problem "$at: COPY --from=$from: not a build stage of this file"
            if [ ${#srcs[@]} -lt 2 ]; then
              problem "$at: COPY $args: a source and a destination expected"
            else
              for c in "${srcs[@]:0:${#srcs[@]}-1}"; do
                c="${c%/}"
                if [ -z "$bundle_dir" ] || { [ "$c" != "$bundle_dir" ] && [[ "$c" != "$bundle_dir"/* ]]; }; then
                  problem "$at: COPY --from=$from $c: the runtime stage copies only the bundle directory (${bundle_dir:-none made by bash scripts/bundle.sh})"
                fi
              done
            fi
          fi
          ;;
        USER) user="$(words_of "$args")" ;;
        VOLUME)
          local v
          for v in $(words_of "$args"); do [ "${v%/}" = /data ] && volume=1; done
          ;;
        EXPOSE)
          local p
          for p in $(words_of "$args"); do [ "${p%/tcp}" = 8080 ] && expose=1; done
          ;;
        HEALTHCHECK)
          local h
          h="$(words_of "$(sed -e 's/^\(--[a-z-]*=[^[:space:]]*[[:space:]]*\)*//' <<<"$args")")"
          if [[ "$h" =~ ^(CMD|cmd)\ (.*)$ ]]; then
            h="$(words_of "${BASH_REMATCH[2]}")"
            [[ " $h " == *" health "* && "$h" == *taplab* ]] && healthcheck=1
            [ $healthcheck -eq 1 ] || problem "$at: HEALTHCHECK CMD $h: it must run 'taplab health --server http://127.0.0.1:8080'"
          else
            problem "$at: HEALTHCHECK $args: it must be CMD taplab health ..."
          fi
          ;;
        CMD) cmd="$(words_of "$args")" ;;
        ENTRYPOINT) entrypoint="$(words_of "$args")" ;;
        *) problem "$at: $kw in the runtime stage: not expected" ;;
      esac
    fi
  done

  [ $saw_setup -eq 1 ] || problem "the build stage never runs 'bash scripts/setup.sh'"
  [ $saw_build -eq 1 ] || problem "the build stage never runs 'bash scripts/build.sh'"
  [ $saw_bundle -eq 1 ] || problem "the build stage never runs 'bash scripts/bundle.sh /DIR'"
  if [ -z "$user" ]; then
    problem "the runtime stage has no USER: it would run as root"
  elif [[ "$user" =~ ^(root|0)(:.*)?$ ]]; then
    problem "the runtime stage's last USER is $user: it must be a non-root user (taplab)"
  fi
  [ $volume -eq 1 ] || problem "the runtime stage has no VOLUME /data"
  [ $expose -eq 1 ] || problem "the runtime stage does not EXPOSE 8080"
  [ $healthcheck -eq 1 ] || problem "the runtime stage has no HEALTHCHECK running 'taplab health'"
  local command=" $entrypoint $cmd "
  [[ "$command" == *" serve "* && "$command" == *" --store /data/taplab.db "* ]] ||
    problem "the default command ($entrypoint $cmd) must be 'taplab serve --store /data/taplab.db ...'"

  # The context: build/ must stay out of it.
  local ignore
  ignore="$(dirname "$file")/$(basename "$file").dockerignore"
  [ -f "$ignore" ] || ignore="$root/.dockerignore"
  if [ ! -f "$ignore" ]; then
    problem "no $(basename "$file").dockerignore beside the Dockerfile (nor .dockerignore at the root): COPY . . would bring build/"
  elif ! grep -qE '^/?build/?$' "$ignore"; then
    problem "$ignore does not leave build/ out of the context"
  fi
}

report() {
  local file="$1"
  if [ ${#problems[@]} -eq 0 ]; then
    echo "check_dockerfile: $file: PASS"
    return 0
  fi
  echo "check_dockerfile: $file: FAIL (${#problems[@]} problem(s)):" >&2
  local p
  for p in "${problems[@]}"; do echo "  - $p" >&2; done
  return 1
}

if [ "${1:-}" = "--self-test" ]; then
  # Broken copies of docker/Dockerfile must each be refused; the real one must pass.
  real="$root/docker/Dockerfile"
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  cp "$real" "$tmp/Dockerfile"
  cp "$root/docker/Dockerfile.dockerignore" "$tmp/Dockerfile.dockerignore"
  check "$tmp/Dockerfile"
  report "$tmp/Dockerfile (a copy of docker/Dockerfile)"
  failures=0
  mutate() {
    local why="$1" sed_script="$2"
    sed -e "$sed_script" "$real" >"$tmp/Dockerfile"
    if cmp -s "$real" "$tmp/Dockerfile"; then
      echo "check_dockerfile: self-test: '$why' did not change the file (update the self-test)" >&2
      failures=$((failures + 1))
      return
    fi
    check "$tmp/Dockerfile"
    if [ ${#problems[@]} -eq 0 ]; then
      echo "check_dockerfile: self-test: NOT refused: $why" >&2
      failures=$((failures + 1))
    else
      echo "check_dockerfile: self-test: refused ($why): ${problems[0]}"
    fi
  }
  mutate "an extra apt-get in the build stage" 's|^RUN bash scripts/build.sh$|RUN apt-get update \&\& apt-get install -y ccache\nRUN bash scripts/build.sh|'
  mutate "cmake called directly" 's|^RUN bash scripts/build.sh$|RUN cmake -S . -B build \&\& cmake --build build|'
  mutate "a script chained with another command" 's|^RUN bash scripts/setup.sh$|RUN bash scripts/setup.sh \&\& rm -rf /var/lib/apt/lists|'
  mutate "an ENV in the build stage" 's|^WORKDIR /src$|WORKDIR /src\nENV CXXFLAGS=-O0|'
  mutate "a base image that is not Debian 12" '0,/^FROM debian:12 AS build$/s||FROM ubuntu:24.04 AS build|'
  mutate "Debian 11" 's|^FROM debian:12 AS runtime$|FROM debian:11 AS runtime|'
  mutate "no USER" '/^USER /d'
  mutate "USER root" 's|^USER taplab$|USER root|'
  mutate "no VOLUME /data" '/^VOLUME /d'
  mutate "no HEALTHCHECK" '/^HEALTHCHECK/,/CMD \[/d'
  mutate "no bundle.sh" '/^RUN bash scripts\/bundle.sh/d'
  mutate "packages installed in the runtime stage" 's|^USER taplab$|RUN apt-get update \&\& apt-get install -y sqlite3\nUSER taplab|'
  mutate "a context file copied into the runtime stage" 's|^USER taplab$|COPY scenes /opt/scenes\nUSER taplab|'
  mutate "something besides the bundle copied from the build stage" 's|^USER taplab$|COPY --from=build /src/build /opt/build\nUSER taplab|'
  mutate "a single-stage image" '/^FROM debian:12 AS runtime$/d'
  rm -f "$tmp/Dockerfile.dockerignore"
  cp "$real" "$tmp/Dockerfile"
  check "$tmp/Dockerfile"
  if [ ! -f "$root/.dockerignore" ]; then
    if [ ${#problems[@]} -eq 0 ]; then
      echo "check_dockerfile: self-test: NOT refused: no .dockerignore" >&2
      failures=$((failures + 1))
    else
      echo "check_dockerfile: self-test: refused (no .dockerignore): ${problems[0]}"
    fi
  fi
  if [ $failures -ne 0 ]; then
    echo "check_dockerfile: self-test: FAIL ($failures)" >&2
    exit 1
  fi
  echo "check_dockerfile: self-test: PASS"
  exit 0
fi

file="${1:-$root/docker/Dockerfile}"
check "$file"
report "$file"

# The Docker image's checks. No Docker engine is needed (none runs on the project's machines):
# docker_dockerfile parses docker/Dockerfile: its build stage runs only scripts/setup.sh,
# scripts/build.sh and scripts/bundle.sh, the runtime stage holds only the bundle, a non-root
# USER, VOLUME /data, EXPOSE 8080 and a HEALTHCHECK (docker_dockerfile_self_test: broken copies
# of the file are refused); docker_bundle runs scripts/bundle.sh on the built taplab and runs the
# bundle with only its own libraries and glibc.
add_test(NAME docker_dockerfile
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_dockerfile.sh ${PROJECT_SOURCE_DIR}/docker/Dockerfile)
add_test(NAME docker_dockerfile_self_test
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_dockerfile.sh --self-test)
add_test(NAME docker_bundle
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_bundle.sh $<TARGET_FILE:taplab>)
set_tests_properties(docker_dockerfile docker_dockerfile_self_test docker_bundle
  PROPERTIES TIMEOUT 120)

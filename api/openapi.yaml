openapi: 3.1.0
info:
  title: taplab
  version: "1"
  description: |
    A queue of tap-protocol jobs for granular packs compacted by fluid-flow pulses (Pica Ciamarra,
    Nicodemi and Coniglio, PRE 73, 2006). A job is a scene (see /v1/scene.schema.json and
    docs/SCENE.md); each of its realizations is a task a worker claims; every tap's record is
    stored as it finishes. All units CGS. Errors are JSON objects {error, detail, field?}.
    A daemon started with --auth tokens.json needs a bearer token on every request but
    GET /v1/health (401 without one; with --public-read GET and HEAD need none); jobs and sweeps
    record their owner, and only the owner or an admin may cancel them (403).
servers:
  - url: http://127.0.0.1:8080
paths:
  /v1/jobs:
    post:
      summary: Submit a job
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "/v1/scene.schema.json"}
      responses:
        "201":
          description: Queued. The Location header names the job.
          headers:
            Location: {schema: {type: string}, description: "/v1/jobs/{id}"}
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Job"}
        "400": {$ref: "#/components/responses/NotJson"}
        "411": {$ref: "#/components/responses/Error"}
        "413": {$ref: "#/components/responses/Error"}
        "422":
          description: The scene is invalid; every problem found is listed.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/SceneErrors"}
        "503": {$ref: "#/components/responses/Error"}
    get:
      summary: List jobs, newest first
      parameters:
        - {name: status, in: query, schema: {type: string, enum: [queued, running, done, failed, cancelled]}}
        - {name: owner, in: query, schema: {type: string}, description: "only this user's jobs (--auth)"}
        - {name: limit, in: query, schema: {type: integer, minimum: 1, maximum: 1000, default: 50}}
        - {name: offset, in: query, schema: {type: integer, minimum: 0, default: 0}}
      responses:
        "200":
          description: A page of jobs (without their scenes) and the total count.
          content:
            application/json:
              schema:
                type: object
                properties:
                  jobs: {type: array, items: {$ref: "#/components/schemas/Job"}}
                  total: {type: integer}
                  limit: {type: integer}
                  offset: {type: integer}
        "400": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}:
    parameters: [{$ref: "#/components/parameters/JobId"}]
    get:
      summary: One job with its resolved scene, progress and timings
      responses:
        "200":
          description: The job.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Job"}
        "404": {$ref: "#/components/responses/Error"}
    delete:
      summary: Cancel a queued or running job
      description: A queued job is cancelled at once; a running one stops within one tap.
      responses:
        "202":
          description: Cancellation requested (or done).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Job"}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}/phi:
    parameters: [{$ref: "#/components/parameters/JobId"}]
    get:
      summary: Phi(n) per realization, and across realizations the mean and standard error per tap
      responses:
        "200":
          description: Tap 0 is the prepared pack.
          content:
            application/json:
              schema:
                type: object
                properties:
                  job: {type: integer}
                  status: {type: string}
                  realizations:
                    type: array
                    items:
                      type: object
                      properties:
                        realization: {type: integer}
                        tap: {type: array, items: {type: integer}}
                        phi: {type: array, items: {type: number}}
                  mean:
                    type: object
                    properties:
                      tap: {type: array, items: {type: integer}}
                      phi: {type: array, items: {type: number}}
                      standard_error: {type: array, items: {type: [number, "null"]}}
                      count: {type: array, items: {type: integer}}
        "404": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}/taps:
    parameters: [{$ref: "#/components/parameters/JobId"}]
    get:
      summary: The per-tap records
      parameters:
        - {name: from, in: query, schema: {type: integer}, description: first tap (inclusive)}
        - {name: to, in: query, schema: {type: integer}, description: last tap (inclusive)}
        - {name: realization, in: query, schema: {type: integer}}
      responses:
        "200":
          description: Records ordered by realization, then tap.
          content:
            application/json:
              schema:
                type: object
                properties:
                  job: {type: integer}
                  taps: {type: array, items: {$ref: "#/components/schemas/Tap"}}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}/events:
    parameters: [{$ref: "#/components/parameters/JobId"}]
    get:
      summary: Server-Sent Events, one per finished tap (event "tap", data a Tap) and per status change (event "status")
      description: Taps already recorded are sent first; the stream ends when the job ends.
      responses:
        "200":
          description: text/event-stream
          content:
            text/event-stream:
              schema: {type: string}
        "404": {$ref: "#/components/responses/Error"}
        "503": {description: "too many event streams are open (each holds an HTTP thread; http_threads - 4 at most)", content: {application/json: {schema: {$ref: "#/components/schemas/Error"}}}}
  /v1/jobs/{id}/fit:
    parameters: [{$ref: "#/components/parameters/JobId"}]
    get:
      summary: "Stretched-exponential fit of the realization mean, Phi(n) = Phi_inf - (Phi_inf - Phi_0) exp[-(n/tau)^c], by Levenberg-Marquardt"
      description: Weighted by the per-tap standard errors when every tap in range has one (two or more realizations); otherwise unweighted with the uncertainties scaled by chi2/dof. A fit that does not converge says so (converged false, message).
      parameters:
        - {name: from, in: query, schema: {type: integer, minimum: 0, default: 0}}
        - {name: to, in: query, schema: {type: integer}, description: default the last recorded tap}
        - {name: c, in: query, schema: {type: number, exclusiveMinimum: 0}, description: fixes the exponent (c=1 is a plain exponential)}
      responses:
        "200":
          description: Parameters with standard errors, chi2/dof, the tap range and point count.
          content:
            application/json:
              schema: {type: object}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}/plots/phi.svg:
    parameters: [{$ref: "#/components/parameters/JobId"}]
    get:
      summary: Phi(n) with error bars and its fit, tap n on a log axis (takes the fit's query parameters)
      responses:
        "200": {description: image/svg+xml}
        "404": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}/plots/{name}.svg:
    parameters:
      - {$ref: "#/components/parameters/JobId"}
      - {name: name, in: path, required: true, schema: {type: string, enum: [voronoi, forces, displacements, gr, msd, heterogeneity, correlations, trajectories]}}
    get:
      summary: An observable's figure, one curve per tap pooled over the realizations
      description: |
        voronoi P(v) (view=collapse: sigma_v P(v) against (v - <v>)/sigma_v); gr g(r); forces
        P(f/<f>) log-y; displacements P(dz) log-y (view=h: P(dh), view=cos: P(cos alpha),
        view=alpha2: single-tap alpha_2^h and alpha_2^z against the tap, view=kurtosis: alpha_2 of the
        total displacement since tap n0 against n - n0, from the stored positions); msd <r^2>(t)
        log-log; heterogeneity xi_p against p [%] with the random expectation xi_p = 0 (view=taps:
        xi_p against the tap, one curve per p; view=fast: where the n_p fastest bulk grains of one
        realization sit at one tap, x-z, one panel per p); correlations <|Delta|> against V_F (view=compression:
        against C, view=volume: <C> against v), with the bins' standard errors; trajectories of the
        chosen grains of one realization, x-z projection relative to the first tap in d (view=xy:
        from above, view=z: z against the tap). Error bars of scalars are the standard errors over
        the realizations.
      parameters:
        - {name: taps, in: query, schema: {type: string}, description: "comma-separated taps (default: four spread over the run; every stored tap for heterogeneity view=taps and displacements view=alpha2)"}
        - {name: view, in: query, schema: {type: string}}
        - {name: realization, in: query, schema: {type: integer, default: 0}, description: trajectories and heterogeneity view=fast}
        - {name: tap, in: query, schema: {type: integer}, description: "heterogeneity view=fast: the tap (default the last with displacements stored)"}
        - {name: n0, in: query, schema: {type: integer, minimum: 0}, description: "displacements view=kurtosis: the tap the total displacement starts from (default: the scene's msd waiting_taps; required without msd); < protocol.taps"}
        - {name: t_w, in: query, schema: {type: integer, minimum: 0}, description: "msd: another waiting time than the scene's; < protocol.taps"}
      responses:
        "200": {description: image/svg+xml}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}/observables:
    parameters: [{$ref: "#/components/parameters/JobId"}]
    get:
      summary: The observables stored for the job (by name, the taps and realizations), and those computed on request from the positions (msd, trajectories)
      responses:
        "200":
          description: The index.
          content:
            application/json:
              schema: {type: object}
        "404": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}/observables/{name}:
    parameters:
      - {$ref: "#/components/parameters/JobId"}
      - {name: name, in: path, required: true, schema: {type: string, enum: [voronoi, gr, forces, displacements, heterogeneity, correlations, msd, trajectories]}}
    get:
      summary: One observable at one tap, pooled over the realizations (histogram counts summed over common edges) or of one realization; msd and trajectories from the stored positions
      parameters:
        - {name: tap, in: query, schema: {type: integer}, description: required except for msd and trajectories}
        - {name: realization, in: query, schema: {type: integer}}
        - {name: t_w, in: query, schema: {type: integer, minimum: 0}, description: "msd only: the waiting time (default the scene's; required when the scene has no msd); < protocol.taps"}
      responses:
        "200":
          description: See docs/OBSERVABLES.md for each observable's members.
          content:
            application/json:
              schema: {type: object}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
        "422": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}/observables/{name}.csv:
    parameters:
      - {$ref: "#/components/parameters/JobId"}
      - {name: name, in: path, required: true, schema: {type: string}}
    get:
      summary: Per-grain raw values of an observable at one tap of one realization (grain, x, y, z, value; undefined values empty)
      parameters:
        - {name: tap, in: query, required: true, schema: {type: integer}}
        - {name: realization, in: query, schema: {type: integer, default: 0}}
      responses:
        "200": {description: text/csv}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/jobs/{id}/positions:
    parameters:
      - {$ref: "#/components/parameters/JobId"}
    get:
      summary: The stored positions of every mobile grain after one tap of one realization, or every stored tap (taps=all) as a trajectory streamed a frame at a time
      description: |
        format=xyz (default) is extended XYZ (OVITO, ASE): the count, a header with Lattice="L 0 0 0 L
        0 0 0 H" (H holds the grains; Origin= when a pack without a floor has grains below z = 0),
        pbc="T T F", Properties=species:S:1:pos:R:3:radius:R:1 and job=, realization=, tap=, then
        one row per grain, positions unwrapped. format=lammps is a LAMMPS text dump frame (read_dump,
        OVITO): ITEM: TIMESTEP the tap, BOX BOUNDS pp pp ff, ATOMS id type x y z ix iy iz radius,
        x and y wrapped into [0, L) with image flags (x + ix L is the unwrapped x to the rounding
        of one subtraction), iz = 0. format=csv is grain,x,y,z unwrapped (taps=all adds a first
        tap column). Every number is the shortest text that reads back as the same double.
        Grains are in the store's order, grain 0 first (id 1 in a dump).
      parameters:
        - {name: tap, in: query, schema: {type: integer, minimum: 0}, description: "the tap (0: the prepared pack); required unless taps=all"}
        - {name: taps, in: query, schema: {type: string, enum: [all]}, description: every stored tap of the realization, in order, one frame each}
        - {name: realization, in: query, schema: {type: integer, minimum: 0, default: 0}}
        - {name: format, in: query, schema: {type: string, enum: [xyz, lammps, csv], default: xyz}}
      responses:
        "200":
          description: text/plain (xyz, lammps) or text/csv, with Content-Disposition naming a file (job-J-rR-tapN.xyz, .dump, .csv; job-J-rR.xyz for taps=all)
          content:
            text/plain:
              schema: {type: string}
            text/csv:
              schema: {type: string}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/compare:
    get:
      summary: Several finished tap jobs side by side (the paper's Figs. 2-5) - per job its fluid velocity V, pulse duration, the compaction fit and D; the power law tau = a V^-beta
      description: Every job must be done, of the tap protocol, and its fit must converge; the error names the first job that is not. The fit takes the query parameters of /v1/jobs/{id}/fit for every job.
      parameters:
        - {$ref: "#/components/parameters/JobList"}
        - {name: from, in: query, schema: {type: integer, minimum: 0, default: 0}}
        - {name: to, in: query, schema: {type: integer}, description: default each job's last tap}
        - {name: c, in: query, schema: {type: number, exclusiveMinimum: 0}, description: fixes the exponent}
      responses:
        "200":
          description: The jobs in the order given, and one power law per pulse duration with two or more velocities.
          content:
            application/json:
              schema:
                type: object
                properties:
                  jobs:
                    type: array
                    items:
                      type: object
                      properties:
                        job: {type: integer}
                        status: {type: string}
                        fluid_velocity: {type: number, description: "V [cm/s], from the scene"}
                        pulse_duration: {type: number, description: "tau_0 [s]"}
                        grains: {type: integer}
                        realizations: {type: integer}
                        taps: {type: integer}
                        fit: {type: object, description: "as GET /v1/jobs/{id}/fit, without job"}
                        diffusion:
                          type: [object, "null"]
                          description: null when the scene has no msd (diffusion_note says why)
                          properties:
                            t_w: {type: integer}
                            D: {type: number, description: "d^2/tap"}
                            standard_error: {type: [number, "null"], description: from the grains' scatter}
                            realization_standard_error: {type: [number, "null"]}
                            realizations: {type: integer}
                        diffusion_note: {type: string}
                  fit_options: {type: object}
                  units: {type: object}
                  tau_power_laws:
                    type: array
                    items:
                      type: object
                      properties:
                        pulse_duration: {type: number}
                        jobs: {type: array, items: {type: integer}}
                        points: {type: integer}
                        beta: {type: object, properties: {value: {type: number}, error: {type: [number, "null"]}}}
                        a: {type: object, properties: {value: {type: number}, error: {type: [number, "null"]}}}
                        weighted: {type: boolean}
                        chi2: {type: number}
                        chi2_per_dof: {type: [number, "null"]}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
        "422": {$ref: "#/components/responses/Error"}
  /v1/compare/phi.svg:
    get:
      summary: Phi(n) of several finished jobs overlaid, each with its fit dashed where it converged (a note names the others), tap n on a log axis
      parameters:
        - {$ref: "#/components/parameters/JobList"}
        - {name: from, in: query, schema: {type: integer}}
        - {name: to, in: query, schema: {type: integer}}
        - {name: c, in: query, schema: {type: number}}
      responses:
        "200": {description: image/svg+xml}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
        "422": {$ref: "#/components/responses/Error"}
  /v1/compare/tau.svg:
    get:
      summary: tau (log-log, with the power law) and Phi_inf against V in two panels, one series per pulse duration
      parameters:
        - {$ref: "#/components/parameters/JobList"}
        - {name: view, in: query, schema: {type: string, enum: [tau, phi_inf, diffusion, stokes_einstein]}, description: "one panel; diffusion: 1/D against V (every job needs msd); stokes_einstein: tau against 1/D"}
        - {name: from, in: query, schema: {type: integer}}
        - {name: to, in: query, schema: {type: integer}}
        - {name: c, in: query, schema: {type: number}}
      responses:
        "200": {description: image/svg+xml}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
        "422": {$ref: "#/components/responses/Error"}
  /v1/sweeps:
    post:
      summary: A sweep - a base scene and axes (scene fields by JSON pointer, each with a list of values) expanded into one ordinary job per point of the axes' product, created together or not at all
      description: The axes are taken in the order of their pointers, the first varying slowest. Every child is validated as a scene (and its initial.from against the store) before anything is created; a 422 lists every problem with its field, child, point and axis (an error of the base scene that every child shares is listed once, with no axis). 503 when the children would take the queue above its limit. The answer is the sweep as GET /v1/sweeps/{id} shows it, with the predicted cost of the whole sweep.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [scene, axes]
              additionalProperties: false
              properties:
                scene: {type: object, description: "the base scene (docs/SCENE.md)"}
                axes: {type: object, minProperties: 1, additionalProperties: {type: array, minItems: 1}, description: "{\"/protocol/fluid_velocity\": [0.2, 0.4], ...}: at most 1000 points in all"}
      responses:
        "201": {description: "the sweep (Location: /v1/sweeps/{id})"}
        "400": {$ref: "#/components/responses/Error"}
        "422": {description: "invalid sweep: errors[] each with field, detail, child, point and axis"}
        "503": {$ref: "#/components/responses/Error"}
    get:
      summary: The sweeps, newest first, each with its status, children and progress (not the jobs' list)
      parameters:
        - {name: limit, in: query, schema: {type: integer, minimum: 1, maximum: 1000, default: 50}}
        - {name: offset, in: query, schema: {type: integer, minimum: 0, default: 0}}
      responses:
        "200": {description: "{sweeps, total, limit, offset}"}
        "400": {$ref: "#/components/responses/Error"}
  /v1/sweeps/{id}:
    parameters:
      - {name: id, in: path, required: true, schema: {type: integer}}
    get:
      summary: One sweep - status (queued, running, done, failed, cancelled, from its children's), axes, the base scene, the predicted cost of the whole sweep, progress, and every child job with its point, status and progress
      responses:
        "200": {description: the sweep}
        "404": {$ref: "#/components/responses/Error"}
    delete:
      summary: Cancels every child job that has not ended
      responses:
        "202": {description: the sweep}
        "404": {$ref: "#/components/responses/Error"}
        "409": {$ref: "#/components/responses/Error"}
  /v1/sweeps/{id}/summary:
    get:
      summary: The children that are done side by side - per point the compaction fit (Phi_inf, Phi_0, tau, c with errors), D from the stationary msd and tau D; across the fluid velocity with every other axis held, tau = a V^-beta and D = b V^beta with beta and its error, and tau D
      parameters:
        - {name: id, in: path, required: true, schema: {type: integer}}
        - {name: from, in: query, schema: {type: integer, minimum: 0, default: 0}}
        - {name: to, in: query, schema: {type: integer}}
        - {name: c, in: query, schema: {type: number, exclusiveMinimum: 0}, description: fixes the exponent}
      responses:
        "200": {description: "{sweep, status, axes, points[], pending[], power_laws[], fit_options, units}"}
        "400": {$ref: "#/components/responses/Error"}
        "404": {$ref: "#/components/responses/Error"}
  /v1/sweeps/{id}/plots/{name}.svg:
    get:
      summary: "A figure of the children that are done: phi (Phi(n) with fits), laws (tau and Phi_inf against V), tau, phi_inf, diffusion (1/D against V), stokes_einstein (tau against 1/D)"
      parameters:
        - {name: id, in: path, required: true, schema: {type: integer}}
        - {name: name, in: path, required: true, schema: {type: string, enum: [phi, laws, tau, phi_inf, diffusion, stokes_einstein]}}
      responses:
        "200": {description: image/svg+xml}
        "404": {$ref: "#/components/responses/Error"}
        "409": {description: no child is done yet}
        "422": {$ref: "#/components/responses/Error"}
  /:
    get:
      summary: A read-only HTML page listing the jobs, 50 a page and newest first, with their status and progress, each job's Phi(n) plot with links to its other figures, and the comparison of the finished jobs
      parameters:
        - {name: page, in: query, schema: {type: integer, minimum: 1, default: 1}, description: "the page of 50 jobs, 1 the newest"}
      responses:
        "200": {description: text/html}
        "400": {description: page is not a whole number of at least 1}
  /v1/health:
    get:
      summary: Liveness and queue summary
      description: Answers 503 (store unavailable) when the store cannot be read, e.g. a PostgreSQL server that is down, so a health check sees it.
      responses:
        "200":
          description: OK
          content:
            application/json:
              schema:
                type: object
                properties:
                  status: {type: string, enum: [ok, stopping]}
                  version: {type: string, description: "the daemon's version, as `taplab --version` prints it"}
                  store: {type: string, enum: [sqlite, postgresql]}
                  workers: {type: integer, description: "this daemon's own workers (0: taplab worker processes run the tasks)"}
                  threads_per_worker: {type: integer}
                  cores: {type: integer, description: CPUs the daemon may run on (its affinity mask)}
                  queued_tasks: {type: integer}
                  running_tasks: {type: integer}
  /metrics:
    get:
      summary: Prometheus text exposition (queue depth, jobs by status, taps finished, particle-steps per second, HTTP requests by route and code, checkpoint cost)
      responses:
        "200":
          description: text/plain; version=0.0.4
          content:
            text/plain:
              schema: {type: string}
  /v1/effects:
    get:
      summary: The effect registry the engine uses, with each effect's parameters, units and defaults
      responses:
        "200":
          description: The registry.
          content:
            application/json:
              schema:
                type: object
                properties:
                  effects:
                    type: array
                    items:
                      type: object
                      properties:
                        name: {type: string}
                        summary: {type: string}
                        requires: {type: [string, "null"]}
                        parameters:
                          type: array
                          items:
                            type: object
                            properties:
                              field: {type: string, description: JSON pointer in the scene}
                              unit: {type: string}
                              default: {}
                              meaning: {type: string}
  /v1/openapi.yaml:
    get:
      summary: This document
      responses:
        "200": {description: application/yaml}
  /v1/scene.schema.json:
    get:
      summary: The JSON Schema of a scene
      responses:
        "200": {description: application/schema+json}
components:
  securitySchemes:
    bearer: {type: http, scheme: bearer, description: "a token of the daemon's --auth file (taplab token add); the CLI sends TAPLAB_TOKEN"}
  parameters:
    JobId: {name: id, in: path, required: true, schema: {type: integer, minimum: 1}}
    JobList: {name: jobs, in: query, required: true, schema: {type: string, example: "1,2,3"}, description: "distinct job ids, comma-separated, at most 50"}
  responses:
    Error:
      description: An error.
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    NotJson:
      description: The body is not JSON.
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
  schemas:
    Error:
      type: object
      required: [error, detail]
      properties:
        error: {type: string}
        detail: {type: string}
        field: {type: string, description: JSON pointer of the offending field}
    SceneErrors:
      type: object
      required: [error, errors]
      properties:
        error: {type: string, const: invalid scene}
        field: {type: string, description: pointer of the first problem}
        detail: {type: string, description: message of the first problem}
        errors:
          type: array
          items:
            type: object
            properties:
              error: {type: string}
              field: {type: string}
              detail: {type: string}
    Job:
      type: object
      properties:
        id: {type: integer}
        status: {type: string, enum: [queued, running, done, failed, cancelled]}
        seed: {type: string, description: unsigned 64-bit seed as decimal text}
        grains: {type: integer}
        realizations: {type: integer}
        taps: {type: integer}
        scene: {type: object, description: the scene with every default resolved}
        progress:
          type: object
          properties:
            records_done: {type: integer}
            records_total: {type: integer, description: "(taps + 1) x realizations for the tap protocol (tap 0 = prepared pack)"}
            fraction: {type: number}
            realizations:
              type: array
              items:
                type: object
                properties:
                  realization: {type: integer}
                  status: {type: string}
                  taps_done: {type: integer}
                  taps_total: {type: integer}
                  attempts: {type: integer}
                  error: {type: string}
        timings:
          type: object
          properties:
            created: {type: string, format: date-time}
            started: {type: [string, "null"], format: date-time}
            finished: {type: [string, "null"], format: date-time}
            elapsed_seconds: {type: number}
            eta_seconds: {type: [number, "null"]}
            particle_steps_per_second: {type: [number, "null"]}
        cost:
          type: object
          properties:
            steps: {type: integer}
            particle_steps: {type: integer}
            wall_seconds: {type: number}
            predicted: {$ref: "#/components/schemas/PredictedCost"}
            measured: {$ref: "#/components/schemas/MeasuredCost"}
        accuracy: {$ref: "#/components/schemas/Accuracy"}
        error: {type: [string, "null"]}
    PredictedCost:
      type: [object, "null"]
      description: Made when the job was submitted, before any worker ran it (null for jobs of an older store). Every estimate names its basis. The job list's entries have it too.
      properties:
        made: {type: string, format: date-time}
        dt: {type: number, description: "[s]"}
        workers: {type: integer}
        pulse_steps: {type: integer, description: "exact: round(pulse_duration / dt)"}
        pulse_basis: {type: string}
        settle_steps: {type: integer}
        settle_basis: {$ref: "#/components/schemas/Basis"}
        preparation_steps: {type: integer, description: tap 0, the dry pour}
        preparation_basis: {$ref: "#/components/schemas/Basis"}
        steps_per_tap: {type: integer, description: pulse_steps + settle_steps}
        particle_steps_per_second: {type: [number, "null"], description: this machine's measured throughput}
        throughput_basis:
          type: object
          properties:
            kind: {type: string, enum: [store, calibration]}
            threads: {type: integer, description: threads per realization the throughput was measured with (the daemon's --threads-per-worker)}
            detail: {type: string}
        wall_seconds_per_tap: {type: [number, "null"]}
        wall_seconds_preparation: {type: [number, "null"]}
        particle_steps: {type: integer}
        wall_seconds: {type: [number, "null"], description: all realizations, summed as cost.wall_seconds is}
        elapsed_seconds: {type: [number, "null"], description: "with the daemon's workers free (queue waiting not included)"}
    Basis:
      type: object
      properties:
        kind: {type: string, enum: [history, rough, exact]}
        detail: {type: string}
        taps: {type: integer, description: history - taps the median is over}
        jobs: {type: array, items: {type: integer}, description: history - the earlier jobs}
        median_settle_time: {type: number, description: "history [s]"}
        settle_time: {type: number, description: "rough [s]"}
    MeasuredCost:
      type: [object, "null"]
      description: From the job's tap records; null before the first. Only in the single-job answers (not in the list).
      properties:
        records: {type: integer}
        taps: {type: integer, description: records after the preparation}
        pulse_steps_per_tap: {type: [number, "null"]}
        settle_steps_per_tap: {type: [number, "null"]}
        settle_steps_median: {type: [number, "null"]}
        steps_per_tap: {type: [number, "null"]}
        wall_seconds_per_tap: {type: [number, "null"]}
        preparation_steps: {type: [number, "null"]}
        wall_seconds_preparation: {type: [number, "null"]}
        particle_steps_per_second: {type: [number, "null"]}
        versus_prediction: {type: object, description: measured / predicted for steps_per_tap, wall_seconds_per_tap, preparation_steps, wall_seconds_preparation, particle_steps_per_second}
    Accuracy:
      type: object
      description: Only in the single-job answers. There is no energy-balance error (docs/API.md says why).
      properties:
        dt: {type: number}
        collision_time: {type: number, description: "t_c of two mobile grains [s]"}
        dt_over_collision_time: {type: number}
        restitution:
          type: object
          description: a head-on collision of two mobile grains integrated by the engine at this dt
          properties:
            scene: {type: number}
            integrated: {type: [number, "null"]}
            error: {type: [number, "null"]}
            relative_error: {type: [number, "null"]}
            impact_speed: {type: number, description: "[cm/s]"}
            contact_steps: {type: integer}
            against_frozen_analytic: {type: number}
        max_overlap: {type: [number, "null"], description: largest overlap / d over all tap records}
        max_overlap_at: {type: [object, "null"], properties: {realization: {type: integer}, tap: {type: integer}}}
    Tap:
      type: object
      properties:
        job: {type: integer}
        realization: {type: integer}
        tap: {type: integer, description: 0 = the prepared pack}
        phi: {type: number, description: bulk volume fraction in the slab}
        slab: {type: array, items: {type: number}, description: "[z_lo, z_hi] cm"}
        pulse_steps: {type: integer}
        settle_steps: {type: integer}
        settle_time: {type: number, description: simulated seconds from the end of the pulse to rest}
        kinetic_energy: {type: number, description: translational, per grain, m g d}
        rotational_energy: {type: number, description: per grain, m g d}
        max_overlap: {type: number, description: largest overlap during the tap, / d}
        wall_seconds: {type: number}
        threads: {type: [integer, "null"], description: threads that stepped the realization in this tap (null for taps recorded before schema 5)}
        sink_steps: {type: [integer, "null"], description: "steps from the end of the pulse until the bulk stopped sinking (its mean vertical velocity back above -0.01 rest_speed sqrt(g d)); the rest of settle_steps is the tail until rest. Null for taps recorded before schema 6 and for a given initial pack (tap 0)"}
        rattlers: {type: integer, description: "grains the jammed rest criterion excused from the force bound at rest (0 under the other criteria)"}
        sleeping: {type: number, description: "sleeping grains (protocol.sleep_speed > 0): the mean number asleep per settle step (0 without sleeping)"}
        sleeping_at_rest: {type: integer, description: "sleeping grains asleep when rest was found (0 without sleeping)"}

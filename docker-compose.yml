# The multi-process deployment on Docker Compose: a router (with the ACL derived from the graph),
# the recorder, the world and five hubs, all from one image, on explicit endpoints.
#
#   docker compose up --build world     # runs one trial at the default configuration, then stops
#   docker compose down
#
# The `setup` service generates the run's credentials and router configuration into a shared
# volume (`mrta acl`), the router listens on tcp/0.0.0.0:7447, every other role connects to
# tcp/router:7447 with its own credentials. The recording lands in ./logs/compose.mcap.
# Settings (graph, policy, drones, ...) are the defaults; pass the same flags to world and hubs
# (and to setup's `mrta acl` for the graph) to change them.

x-mrta: &mrta
  image: mrta:local
  build:
    context: .
    dockerfile_inline: |
      FROM python:3.11-slim
      COPY . /src
      RUN pip install --no-cache-dir /src
      WORKDIR /src
  volumes:
    - mrta-run:/run/mrta
    - ./logs:/src/logs

services:
  setup:
    <<: *mrta
    command: >-
      sh -c "mrta acl --run compose --credentials-dir /run/mrta/credentials > /run/mrta/router.json5"
  router:
    <<: *mrta
    depends_on:
      setup:
        condition: service_completed_successfully
    command: mrta router --config /run/mrta/router.json5 --listen tcp/0.0.0.0:7447
    ports: ["7447:7447"]
  recorder:
    <<: *mrta
    depends_on: [router]
    command: >-
      mrta record --connect tcp/router:7447 --run compose --out logs/compose.mcap
      --credentials /run/mrta/credentials/recorder.credentials
  hub1:
    <<: *mrta
    depends_on: [router]
    command: >-
      mrta hub --hub 1 --connect tcp/router:7447 --run compose
      --credentials /run/mrta/credentials/hub1.credentials
  hub2:
    <<: *mrta
    depends_on: [router]
    command: >-
      mrta hub --hub 2 --connect tcp/router:7447 --run compose
      --credentials /run/mrta/credentials/hub2.credentials
  hub3:
    <<: *mrta
    depends_on: [router]
    command: >-
      mrta hub --hub 3 --connect tcp/router:7447 --run compose
      --credentials /run/mrta/credentials/hub3.credentials
  hub4:
    <<: *mrta
    depends_on: [router]
    command: >-
      mrta hub --hub 4 --connect tcp/router:7447 --run compose
      --credentials /run/mrta/credentials/hub4.credentials
  hub5:
    <<: *mrta
    depends_on: [router]
    command: >-
      mrta hub --hub 5 --connect tcp/router:7447 --run compose
      --credentials /run/mrta/credentials/hub5.credentials
  world:
    <<: *mrta
    depends_on: [recorder, hub1, hub2, hub3, hub4, hub5]
    command: >-
      mrta world --connect tcp/router:7447 --run compose --wait-for recorder
      --credentials /run/mrta/credentials/world.credentials

volumes:
  mrta-run: {}

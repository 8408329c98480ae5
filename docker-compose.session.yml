# A real participant's session on the compose rig: what `python -m rig session` runs, in containers.
#
#   SC_PARTICIPANT=7 SC_PUBLISH_HOST=0.0.0.0 \
#     docker compose -f docker-compose.yml -f docker-compose.override.yml -f docker-compose.session.yml up -d
#   docker compose logs viz_bridge | grep "experimenter console"   # the console's URL and token
#
# The participant's pad is read by the headset's (or any) page and sent over the viz bridge
# (input --source browser); add docker-compose.gamepad.yml after this file for a pad on the host
# instead. The study runner waits for the experimenter's console (https://HOST:8443/experimenter):
# tutorial, SC_PRACTICE s of practice [120], then each round on "start round"; the surveys are on
# https://HOST:8443/survey. Recordings and progress are in the volume rig-data; restarting the
# study container (or `up` again) resumes at the first trial not completed. Keep SC_LOCKSTEP unset.
services:
  input:
    command: ["sc-service", "input", "--source", "browser"]
  study:
    command: ["sc-service", "study", "--participant", "${SC_PARTICIPANT:-1}", "--study-seed", "${SC_STUDY_SEED:-0}",
              "--objects", "${SC_OBJECTS:-A,B,C,D}", "--survey", "web", "--console",
              "--practice", "${SC_PRACTICE:-120}", "--out", "/data/study"]

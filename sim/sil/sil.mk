# sil.mk - the SIL and PIL of RUN's policy: one command for every system (python -m sim.sil asks
# the system's link whether a simulated-actuator stage goes between the tiers and the plant).
# Included by the top-level Makefile after firmware/firmware.mk, which defines FW_OUT,
# POLICY_DIR and the firmware / firmware-m4 targets these build on.

SIL_EPISODES ?= 20
SIL_ARGS ?=
SIL = $(PY) -m sim.sil $(call q,$(RUN)) --policy-dir $(call q,$(POLICY_DIR))

##@ SIL and PIL
sil: firmware ## fly RUN's policy in MuJoCo in lockstep: torch, in-process C, firmware over CAN (over simulated actuators where the link has an actuator protocol; SIL_EPISODES=20, SIL_ARGS=--realtime)
	$(SIL) --firmware $(call q,$(FW_OUT)/host/firmware) --episodes $(call q,$(SIL_EPISODES)) \
		--out $(call q,build/sil/$(notdir $(RUN))) $(SIL_ARGS)

pil: firmware-m4 ## processor in the loop: RUN's Cortex-M4F firmware.elf under unicorn vs the C tier (SIL_EPISODES=20)
	$(SIL) --tiers c,pil --pil-elf $(call q,$(FW_OUT)/m4/firmware.elf) \
		--episodes $(call q,$(SIL_EPISODES)) --out $(call q,build/sil/$(notdir $(RUN))-pil) $(SIL_ARGS)

bench-sil: firmware ## SIL targets over 100 episodes (parity, 1 pp success, firmware vs C loop rates in one run), then a 5-minute fuzz
	$(SIL) --firmware $(call q,$(FW_OUT)/host/firmware) --episodes 100 --bench \
		--out $(call q,build/sil/$(notdir $(RUN))-bench) $(SIL_ARGS)
	$(MAKE) --no-print-directory fuzz FUZZ_SECONDS=300

.PHONY: sil pil bench-sil

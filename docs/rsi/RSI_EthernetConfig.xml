<!--
  rtctl: robot-side RSI ethernet config, Cartesian corrections, RSI_ON(#RELATIVE)  [the default]

  Copy to the controller next to the RSI context (C:\KRC\ROBOTER\Config\User\Common\SensorInterface\)
  and name it in the ETHERNET object's ConfigFile parameter.  See docs/rsi/README.md.

  Must match the daemon's config (rtctl/runtime/config.py, [rsi]):
    IP_NUMBER  = the sensor PC's address on the robot network  = rsi.listen_host
    PORT       = rsi.listen_port                                (default 49152)
    SENTYPE    = rsi.sentype                                    (default ImFree)
    RKorr      = rsi.cartesian_element, rsi.correction = "cartesian", rsi.mode = "relative"
  and rsi.robot_address = the KRC4's own address on that network (only its packets are obeyed).
-->
<ROOT>
   <CONFIG>
      <IP_NUMBER>192.168.1.20</IP_NUMBER>  <!-- the sensor PC running rtctl (example address) -->
      <PORT>49152</PORT>
      <SENTYPE>ImFree</SENTYPE>            <!-- comes back as <Sen Type="ImFree"> -->
      <ONLYSEND>FALSE</ONLYSEND>           <!-- FALSE: the robot waits for a reply every cycle -->
   </CONFIG>
   <!-- What the robot sends every IPO cycle.  The order here is the order on the wire; rtctl's
        fast parser expects exactly this order (anything else goes through the full parser). -->
   <SEND>
      <ELEMENTS>
         <ELEMENT TAG="DEF_RIst" TYPE="DOUBLE" INDX="INTERNAL" />   <!-- <RIst X Y Z A B C/> actual -->
         <ELEMENT TAG="DEF_RSol" TYPE="DOUBLE" INDX="INTERNAL" />   <!-- <RSol .../> commanded -->
         <ELEMENT TAG="DEF_AIPos" TYPE="DOUBLE" INDX="INTERNAL" />  <!-- <AIPos A1..A6/> actual -->
         <ELEMENT TAG="DEF_ASPos" TYPE="DOUBLE" INDX="INTERNAL" />  <!-- <ASPos A1..A6/> commanded -->
         <ELEMENT TAG="DEF_Delay" TYPE="LONG" INDX="INTERNAL" />    <!-- <Delay D=".."/> late count -->
      </ELEMENTS>
   </SEND>
   <!-- What the robot reads from each reply: ETHERNET outputs 1..6 -> POSCORR CorrX..CorrC.
        HOLDON="0": a missed reply contributes zero.  In #RELATIVE mode every value is an
        increment, and HOLDON="1" would re-apply the last increment on a miss - extra motion
        nobody commanded. -->
   <RECEIVE>
      <ELEMENTS>
         <ELEMENT TAG="RKorr.X" TYPE="DOUBLE" INDX="1" HOLDON="0" />
         <ELEMENT TAG="RKorr.Y" TYPE="DOUBLE" INDX="2" HOLDON="0" />
         <ELEMENT TAG="RKorr.Z" TYPE="DOUBLE" INDX="3" HOLDON="0" />
         <ELEMENT TAG="RKorr.A" TYPE="DOUBLE" INDX="4" HOLDON="0" />
         <ELEMENT TAG="RKorr.B" TYPE="DOUBLE" INDX="5" HOLDON="0" />
         <ELEMENT TAG="RKorr.C" TYPE="DOUBLE" INDX="6" HOLDON="0" />
      </ELEMENTS>
   </RECEIVE>
</ROOT>
